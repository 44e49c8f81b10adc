"""Solidity metrics tell a solid part from a skin around it, and completion on the unseen side
from the seen surface.
"""

import numpy as np
import pytest
import trimesh

from models.metrics.solidity import (
    HOLLOW_VOLUME_RATIO,
    reference_solidity,
    shell_thickness,
    solidity,
    visible_from,
)
from models.structures import Mesh


def _mesh(t: trimesh.Trimesh) -> Mesh:
    return Mesh(vertices=np.asarray(t.vertices, np.float64), faces=np.asarray(t.faces, np.int64), units="mm")


def _hollow_box(size: float, wall: float) -> Mesh:
    outer = trimesh.creation.box((size, size, size))
    inner = trimesh.creation.box((size - 2 * wall,) * 3)
    inner.invert()  # the cavity's faces point into it: a closed shell around an empty inside
    return _mesh(trimesh.util.concatenate([outer, inner]))


def test_a_solid_box_is_as_thick_as_it_is_wide():
    thickness = shell_thickness(_mesh(trimesh.creation.box((100.0, 100.0, 100.0))))
    assert thickness["median"] == pytest.approx(100.0, rel=0.02)
    assert thickness["relative"] == pytest.approx(1.0, rel=0.02)
    assert thickness["hit_share"] == 1.0


def test_a_hollow_box_is_as_thick_as_its_wall():
    thickness = shell_thickness(_hollow_box(100.0, 2.0))
    assert thickness["median"] == pytest.approx(2.0, rel=0.05)


def test_a_thin_shell_and_a_high_genus_are_warned_about():
    codes = {w["code"] for w in solidity(_hollow_box(100.0, 1.0), "mm")["warnings"]}
    assert "thin_shell" in codes
    many_holes = trimesh.creation.box((200.0, 200.0, 10.0))
    for i in range(4):
        for j in range(3):
            hole = trimesh.creation.cylinder(radius=5.0, height=30.0)
            hole.apply_translation([-60 + 40 * i, -40 + 40 * j, 0])
            many_holes = many_holes.difference(hole)
    report = solidity(_mesh(many_holes), "mm")
    assert report["genus"] == 12
    assert "implausible_genus" in {w["code"] for w in report["warnings"]}
    assert solidity(_mesh(trimesh.creation.box((100.0, 80.0, 60.0))), "mm")["warnings"] == []


def test_a_shell_of_the_reference_is_hollow_and_the_reference_itself_is_not():
    reference = _mesh(trimesh.creation.box((100.0, 100.0, 100.0)))
    shell = reference_solidity(_hollow_box(100.0, 3.0), reference, None)
    assert shell["volume_ratio"] < HOLLOW_VOLUME_RATIO and shell["hollow"] is True
    assert shell["genus_error"] is None  # two closed surfaces: no single genus to compare
    itself = reference_solidity(reference, reference, None)
    assert itself["volume_ratio"] == pytest.approx(1.0) and itself["hollow"] is False


def test_only_the_faces_a_scanner_can_see_are_seen():
    box = _mesh(trimesh.creation.box((100.0, 100.0, 100.0)))
    points = np.array([[50.0, 0, 0], [-50.0, 0, 0], [0, 50.0, 0]])
    normals = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]])
    assert visible_from(box, points, normals, np.array([[500.0, 0.0, 0.0]])).tolist() == [True, False, False]
    assert visible_from(box, points, normals, np.array([[500.0, 500.0, 0.0]])).tolist() == [True, False, True]


def test_completeness_is_split_by_what_the_scanners_saw():
    reference = _mesh(trimesh.creation.box((100.0, 100.0, 100.0)))
    # the seen face (+x) reconstructed, the rest missing: a slab on the scanner's side
    slab = trimesh.creation.box((10.0, 100.0, 100.0))
    slab.apply_translation([45.0, 0, 0])
    report = reference_solidity(_mesh(slab), reference, np.array([[500.0, 0.0, 0.0]]))
    assert 0.1 < report["seen_share"] < 0.25
    assert report["completeness_seen"]["recall@0.01"] > 0.95
    assert report["completeness_unseen"]["recall@0.01"] < 0.3
