"""Part families: watertight single bodies within their size ranges, deterministic by seed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from models.data.parts import FAMILIES, make_part, part_params, sample_params
from models.errors import UnknownComponent

#: seeds per family: enough to hit the branches of every family (choices, optional features)
SEEDS = [*range(10), 1_000_000, 2_000_017, 3_000_031, 123_456_789]


@pytest.mark.parametrize("family", list(FAMILIES))
def test_make_part_every_family_watertight_one_body_within_size(family):
    lo_size, hi_size = FAMILIES[family].size_mm
    for seed in SEEDS:
        mesh = make_part(family, seed)
        assert mesh.is_watertight, (family, seed)
        assert mesh.is_winding_consistent, (family, seed)
        assert mesh.body_count == 1, (family, seed)
        assert mesh.volume > 0, (family, seed)
        largest = float(mesh.extents.max())
        assert lo_size <= largest <= hi_size, (family, seed, largest)
        lo, hi = mesh.bounds
        assert lo[2] == pytest.approx(0.0, abs=1e-9)  # resting on the floor
        assert np.allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-9)


def test_families_cover_at_least_twelve_kinds_with_documented_params():
    assert len(FAMILIES) >= 12
    for fam in FAMILIES.values():
        fields = dataclasses.fields(fam.params)
        assert fields, fam.name
        for f in fields:
            assert f.metadata.get("doc"), (fam.name, f.name)
            assert f.metadata["kind"] in ("float", "int", "choice")


@pytest.mark.parametrize("family", list(FAMILIES))
def test_part_params_within_declared_ranges(family):
    for seed in range(30):
        p = sample_params(FAMILIES[family].params, np.random.default_rng(seed))
        for f in dataclasses.fields(p):
            v = getattr(p, f.name)
            if f.metadata["kind"] == "choice":
                assert v in f.metadata["options"]
            else:
                lo, hi = f.metadata["range"]
                assert lo <= v <= hi, (family, f.name, v)


@pytest.mark.parametrize("family", ["flange", "gear", "pipe_run", "bracket_on_plate"])
def test_make_part_same_seed_gives_identical_mesh(family):
    a, b = make_part(family, 42), make_part(family, 42)
    assert np.array_equal(a.vertices, b.vertices)
    assert np.array_equal(a.faces, b.faces)
    assert a.metadata["params"] == b.metadata["params"]
    assert dataclasses.asdict(part_params(family, 42)) == a.metadata["params"]


@pytest.mark.parametrize("family", list(FAMILIES))
def test_make_part_different_seeds_give_different_parts(family):
    a, b = make_part(family, 7), make_part(family, 8)
    assert a.metadata["params"] != b.metadata["params"]
    assert a.vertices.shape != b.vertices.shape or not np.allclose(a.vertices, b.vertices)


def test_make_part_unknown_family_raises_unknown_component():
    with pytest.raises(UnknownComponent) as e:
        make_part("spaceship", 0)
    assert "flange" in e.value.details["valid"]


def test_make_part_assemblies_are_one_volume_larger_than_their_base():
    # the bracket and bolts add volume on top of the plate: the union did not drop them
    mesh = make_part("bracket_on_plate", 5)
    p = mesh.metadata["params"]
    assert mesh.extents[2] > p["plate_thickness"] + p["bracket_height"] * 0.9
    assert mesh.body_count == 1


def test_make_part_replaces_a_draw_that_fails_its_checks():
    # plate seed 1044's first draw has large overlapping holes that cut an island free (2 bodies)
    mesh = make_part("plate", 1044)
    assert mesh.metadata["attempt"] == 1
    assert mesh.body_count == 1 and mesh.is_watertight
    assert make_part("plate", 1043).metadata["attempt"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("family", list(FAMILIES))
def test_make_part_many_seeds_all_valid_and_within_size(family):
    lo_size, hi_size = FAMILIES[family].size_mm
    for seed in range(1000, 1150):
        mesh = make_part(family, seed)
        assert mesh.is_watertight and mesh.body_count == 1 and mesh.volume > 0, (family, seed)
        assert lo_size <= mesh.extents.max() <= hi_size, (family, seed)
