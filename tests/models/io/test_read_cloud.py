"""The public entry points: read_cloud, write_cloud, probe; the typed-error guarantee."""

import contextlib

import numpy as np
import pytest

from models.errors import InvalidInput
from models.io import CloudInfo, probe, read_cloud, write_cloud

SAMPLE_CLOUDS = {
    "milk.pcd": 13704,
    "milk_color.pcd": 13704,
    "4096_obj_06.pcd": 4096,
    "bunnyInt32.e57": 30571,
    "simple.las": 1065,
    "simple.copc.laz": 1065,
    "autzen_trim.laz": 110000,
    "multiple-and-transform.ptx": 8,
    "1.2-with-color.ptx": 1065,
    "autzen.pts": 10,
    "data.xyz": 400,
    "plate_holes.STL": 618,
    "20mm-xyz-cube.stl": 132,
    "obj_06.stl": 2840,
}


@pytest.mark.parametrize("name", sorted(SAMPLE_CLOUDS))
def test_read_cloud_every_sample(samples_dir, name):
    c = read_cloud(samples_dir / name)
    assert len(c) == SAMPLE_CLOUDS[name]
    assert c.points.dtype == np.float32 and np.isfinite(c.points).all()


def test_read_cloud_samples_are_small_and_documented(samples_dir):
    files = [p for p in samples_dir.iterdir() if p.is_file()]
    assert sum(p.stat().st_size for p in files) < 5_000_000
    readme = (samples_dir / "README.md").read_text()
    assert "Quickstart sample" in readme
    for p in files:
        if p.name != "README.md":
            assert f"`{p.name}`" in readme, p.name


def test_read_cloud_wrong_extension_is_read_by_content(tmp_path, samples_dir):
    misnamed = tmp_path / "scan.xyz"
    misnamed.write_bytes((samples_dir / "milk.pcd").read_bytes())
    c = read_cloud(misnamed)
    assert c.source_format == "pcd" and len(c) == 13704


def test_read_cloud_bytes_equal_path(samples_dir):
    path = samples_dir / "simple.las"
    np.testing.assert_array_equal(read_cloud(path.read_bytes()).points, read_cloud(path).points)


def test_read_cloud_empty_file_is_no_points(tmp_path):
    (tmp_path / "empty.ply").write_bytes(b"")
    with pytest.raises(InvalidInput) as err:
        read_cloud(tmp_path / "empty.ply")
    assert err.value.code == "no_points"


def test_read_cloud_garbage_is_unrecognised(tmp_path):
    (tmp_path / "x.ply").write_bytes(np.random.default_rng(5).bytes(4096))
    with pytest.raises(InvalidInput) as err:
        read_cloud(tmp_path / "x.ply")
    assert err.value.code == "unrecognised_format"


def test_read_cloud_missing_file_is_typed(tmp_path):
    with pytest.raises(InvalidInput) as err:
        read_cloud(tmp_path / "nope.ply")
    assert err.value.code == "unreadable_file"


def test_read_cloud_over_max_bytes_is_too_large_without_reading(samples_dir):
    with pytest.raises(InvalidInput) as err:
        read_cloud(samples_dir / "milk.pcd", max_bytes=1000)
    assert err.value.code == "too_large" and err.value.details["max_bytes"] == 1000


def test_read_cloud_forced_format_outside_the_list_is_unsupported(samples_dir):
    with pytest.raises(InvalidInput) as err:
        read_cloud(samples_dir / "milk.pcd", format="fbx")
    assert err.value.code == "unsupported_format"


def test_read_cloud_forced_wrong_format_is_a_typed_error(samples_dir):
    with pytest.raises(InvalidInput):
        read_cloud(samples_dir / "milk.pcd", format="las")


def test_read_cloud_max_points_subsamples_deterministically(samples_dir):
    a = read_cloud(samples_dir / "milk.pcd", max_points=1000, seed=3)
    b = read_cloud(samples_dir / "milk.pcd", max_points=1000, seed=3)
    assert len(a) == 1000 and a.meta["subsampled_from"] == 13704
    np.testing.assert_array_equal(a.points, b.points)


def test_read_cloud_max_points_above_the_count_keeps_everything(samples_dir):
    assert len(read_cloud(samples_dir / "data.xyz", max_points=10**6)) == 400


def test_write_cloud_unknown_format_is_unsupported(tmp_path, cloud):
    with pytest.raises(InvalidInput) as err:
        write_cloud(cloud, tmp_path / "c.las")
    assert err.value.code == "unsupported_format"


def test_write_cloud_is_atomic_no_tmp_left(tmp_path, cloud):
    write_cloud(cloud, tmp_path / "c.ply")
    assert [p.name for p in tmp_path.iterdir()] == ["c.ply"]


def test_probe_reports_true_bbox_units_and_scans(samples_dir):
    info = probe(samples_dir / "multiple-and-transform.ptx")
    assert isinstance(info, CloudInfo)
    assert info.format == "ptx" and info.point_count == 8 and info.scans == 2 and info.units == "m"
    assert info.bbox_min[0] == pytest.approx(636699.38, abs=0.01)
    assert info.bbox_max[2] == pytest.approx(446.39, abs=0.01)
    feet = probe(samples_dir / "autzen_trim.laz")
    assert feet.units == "ft" and feet.extra["colors"] and feet.scans == 0


# ----------------------------------------------------------------------------- the guarantee

FUZZ_SAMPLES = ["milk.pcd", "4096_obj_06.pcd", "simple.las", "simple.copc.laz",
                "1.2-with-color.ptx", "multiple-and-transform.ptx", "autzen.pts", "data.xyz", "plate_holes.STL",
                "bunnyInt32.e57"]  # fmt: skip


@pytest.mark.parametrize("name", FUZZ_SAMPLES)
def test_read_cloud_truncations_raise_only_invalid_input(samples_dir, name):
    """Cut every sample at several places: either a cloud or InvalidInput, nothing else."""
    data = (samples_dir / name).read_bytes()
    for frac in (0.0, 0.05, 0.5, 0.999):
        with contextlib.suppress(InvalidInput):
            read_cloud(data[: int(len(data) * frac)])


@pytest.mark.parametrize("name", [n for n in FUZZ_SAMPLES if not n.endswith(".e57")])
def test_read_cloud_byte_flips_raise_only_invalid_input(samples_dir, name):
    """Overwrite random byte runs (header and body): either a cloud or InvalidInput."""
    original = (samples_dir / name).read_bytes()
    rng = np.random.default_rng(11)
    for _ in range(5):
        data = bytearray(original)
        start = int(rng.integers(0, len(data)))
        length = int(rng.integers(1, 64))
        data[start : start + length] = rng.integers(
            0, 256, len(data[start : start + length]), dtype=np.uint8
        ).tobytes()
        with contextlib.suppress(InvalidInput):
            read_cloud(bytes(data))


@pytest.mark.parametrize(
    "data",
    [
        b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nend_header\n"
        + b"\0" * 12,
        b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty blob x\nend_header\n",
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
        b"end_header\nfoo bar baz\n",
        b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n",
        b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH -1\nHEIGHT 1\nDATA binary\n",
        b"LASF" + b"\xff" * 400,
        b"ASTM-E57" + b"\xff" * 100,
        b"\x93NUMPY\x01\x00\xff\xff",
        b"glTF\x02\x00\x00\x00" + b"\xff" * 50,
    ],
)
def test_read_cloud_hand_made_malformed_headers_raise_invalid_input(data):
    with pytest.raises(InvalidInput):
        read_cloud(data)
