"""Shards: written atomically, read back field for field, bad files rejected with stable codes."""

from __future__ import annotations

import numpy as np
import pytest

from models.data.dataset import FORMAT_VERSION, encode_part, load_part, save_part
from models.data.generate import GenerateConfig, make_sample
from models.errors import InvalidInput

SMALL = GenerateConfig(
    n_surface=2000, n_uniform=1000, n_near=1001, presets=("clean", "noisy"), scans_per_preset=2
)


@pytest.fixture(scope="module")
def sample():
    return make_sample("val", 3, SMALL)


def test_save_then_load_part_round_trips_every_field(sample, tmp_path):
    path = tmp_path / "p.npz"
    save_part(sample, path)
    back = load_part(path)
    assert (back.family, back.seed, back.split, back.index) == (sample.family, sample.seed, "val", 3)
    assert back.params == sample.params
    assert np.array_equal(back.mesh_vertices, sample.mesh_vertices)
    assert np.array_equal(back.mesh_faces, sample.mesh_faces)
    assert np.array_equal(back.surface_points, sample.surface_points)
    assert np.array_equal(back.occ_points, sample.occ_points)
    assert np.array_equal(back.occ_inside, sample.occ_inside)  # bit-packing undone, odd count
    assert back.occ_counts.tolist() == [1000, 501, 500]
    assert list(back.scans) == ["clean", "noisy"] and all(len(v) == 2 for v in back.scans.values())
    for preset, scans in sample.scans.items():
        for a, b in zip(scans, back.scans[preset]):
            assert np.array_equal(a.points, b.points)
            assert np.array_equal(a.scan_index, b.scan_index)
            assert np.array_equal(a.is_outlier, b.is_outlier) and np.array_equal(a.is_floor, b.is_floor)
            assert a.seed == b.seed
    assert back.mesh().is_watertight
    assert [p.name for p in tmp_path.iterdir()] == ["p.npz"]  # no temporary file left behind


def test_part_sample_is_in_millimetres_with_its_bbox(sample):
    assert sample.units == "mm"
    assert np.allclose(sample.bbox_min, sample.mesh_vertices.min(axis=0))
    assert np.allclose(sample.bbox_max, sample.mesh_vertices.max(axis=0))
    cloud = sample.scans["noisy"][0].to_cloud()
    assert cloud.units == "mm" and cloud.scanner_positions.shape == (2, 3)
    assert sample.scans["noisy"][0].is_outlier.any() and sample.scans["noisy"][0].is_floor.any()
    assert not sample.scans["clean"][0].is_outlier.any()


def test_load_part_garbage_raises_corrupt_file(tmp_path):
    path = tmp_path / "bad.npz"
    path.write_bytes(b"not a zip at all")
    with pytest.raises(InvalidInput) as e:
        load_part(path)
    assert e.value.code == "corrupt_file"


def test_load_part_other_format_version_raises_unsupported_format(sample, tmp_path):
    arrays = encode_part(sample)
    arrays["format_version"] = np.int64(FORMAT_VERSION + 1)
    path = tmp_path / "future.npz"
    np.savez_compressed(path, **arrays)
    with pytest.raises(InvalidInput) as e:
        load_part(path)
    assert e.value.code == "unsupported_format"


def test_load_part_missing_field_raises_corrupt_file(sample, tmp_path):
    arrays = encode_part(sample)
    del arrays["occ_points"]
    path = tmp_path / "partial.npz"
    np.savez_compressed(path, **arrays)
    with pytest.raises(InvalidInput) as e:
        load_part(path)
    assert e.value.code == "corrupt_file"
