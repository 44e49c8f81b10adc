"""Generation: disjoint seed ranges, round-robin families, resume, and the committed test manifest."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from models.data.dataset import content_hash
from models.data.generate import (
    FAMILY_ORDER,
    SPLIT_SEEDS,
    TEST_PARTS_PER_FAMILY,
    GenerateConfig,
    generate,
    part_of,
    shard_is_complete,
    shard_name,
)
from models.data.parts import make_part, params_dict, part_params
from models.errors import InvalidInput

TINY = GenerateConfig(n_surface=500, n_uniform=300, n_near=300, presets=("single-view",), scans_per_preset=1)
MANIFEST = Path(__file__).resolve().parents[3] / "models" / "data" / "test_manifest.json"


def test_part_of_splits_use_disjoint_seed_ranges_and_round_robin_families():
    seeds = {s: {part_of(s, i)[1] for i in range(0, 200_000, 997)} for s in SPLIT_SEEDS}
    assert not (seeds["train"] & seeds["val"]) and not (seeds["val"] & seeds["test"])
    assert not (seeds["train"] & seeds["test"])
    fams = [part_of("train", i)[0] for i in range(2 * len(FAMILY_ORDER))]
    assert fams == list(FAMILY_ORDER) * 2


def test_part_of_unknown_split_raises_invalid_option():
    with pytest.raises(InvalidInput) as e:
        part_of("holdout", 0)
    assert e.value.code == "invalid_option"


def test_generate_writes_shards_and_resumes_skipping_complete_ones(tmp_path):
    first = generate("val", 2, tmp_path, workers=1, config=TINY)
    assert first["made"] == 2 and first["skipped"] == 0 and not first["failed"]
    names = sorted(p.name for p in tmp_path.glob("*.npz"))
    assert names == [shard_name("val", 0), shard_name("val", 1)]
    # a truncated shard (e.g. a copy cut short) is redone, complete ones are skipped
    (tmp_path / names[1]).write_bytes((tmp_path / names[1]).read_bytes()[:100])
    assert not shard_is_complete(tmp_path / names[1])
    second = generate("val", 2, tmp_path, workers=1, config=TINY)
    assert second["skipped"] == 1 and second["made"] == 1
    assert shard_is_complete(tmp_path / names[1])


def test_committed_test_manifest_matches_the_generator():
    doc = json.loads(MANIFEST.read_text())
    assert doc["split"] == "test" and doc["seed_base"] == SPLIT_SEEDS["test"]
    assert doc["count"] == TEST_PARTS_PER_FAMILY * len(FAMILY_ORDER) == len(doc["parts"])
    assert doc["families"] == list(FAMILY_ORDER)
    assert {p["family"] for p in doc["parts"]} == set(FAMILY_ORDER)
    for entry in doc["parts"][:: max(1, len(doc["parts"]) // 6)]:
        family, seed = part_of("test", entry["index"])
        assert (entry["family"], entry["seed"]) == (family, seed)
        assert entry["params"] == params_dict(part_params(family, seed))
        mesh = make_part(family, seed)
        mesh_hash = content_hash(
            {"v": np.asarray(mesh.vertices, dtype=np.float64), "f": np.asarray(mesh.faces, dtype=np.int32)}
        )
        assert mesh_hash == entry["mesh_sha256"], entry["file"]


def test_committed_test_manifest_content_hash_reproduces_a_whole_shard():
    # every array of the shard (samples, labels, scans), not only the mesh, comes back bit for bit
    from models.data.dataset import encode_part
    from models.data.generate import make_sample

    doc = json.loads(MANIFEST.read_text())
    entry = doc["parts"][1]
    sample = make_sample(
        "test",
        entry["index"],
        GenerateConfig(
            **{
                **doc["config"],
                "sigmas": tuple(doc["config"]["sigmas"]),
                "presets": tuple(doc["config"]["presets"]),
            }
        ),
    )
    assert content_hash(encode_part(sample)) == entry["content_sha256"]


def test_installed_csg_and_mesh_libraries_are_the_ones_that_made_the_committed_manifest():
    # a different manifold3d or trimesh builds other meshes: say so before the hashes disagree
    from models.versions import library_versions

    recorded = json.loads(MANIFEST.read_text())["libraries"]
    installed = library_versions(("manifold3d", "trimesh"))
    assert installed == {k: recorded[k] for k in installed}, (
        f"installed {installed}, the test manifest was made with {recorded}: install from "
        "requirements/lock.txt (make setup), or regenerate the manifest and re-measure (make upgrade-check)"
    )
