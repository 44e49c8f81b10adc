"""LAS/LAZ: scale and offset, recentring, CRS units, malformed files."""

import numpy as np
import pytest

from models.errors import InvalidInput
from models.io import read_cloud
from models.io.las import write_las
from models.structures import PointCloud

pytest.importorskip("laspy")


def _georeferenced(n: int = 500) -> tuple[PointCloud, np.ndarray]:
    rng = np.random.default_rng(3)
    true = np.array([636000.0, 849000.0, 400.0]) + rng.random((n, 3)) * [100, 100, 10]
    true = np.round(true, 3)  # on the 1 mm LAS grid
    offset = np.array([636000.0, 849000.0, 400.0])
    cloud = PointCloud(
        points=(true - offset).astype(np.float32),
        offset=offset,
        colors=rng.integers(0, 256, (n, 3), dtype=np.uint8),
        intensity=rng.integers(0, 1000, n).astype(np.float32),
    )
    return cloud, true


@pytest.mark.parametrize("compress", [False, True])
def test_las_round_trip_keeps_millimetres_at_state_plane_magnitudes(tmp_path, compress):
    cloud, true = _georeferenced()
    path = tmp_path / ("c.laz" if compress else "c.las")
    write_las(cloud, path, compress=compress)
    back = read_cloud(path)
    assert back.source_format == ("laz" if compress else "las")
    assert np.abs(back.offset).max() > 1e4  # recentred ...
    assert np.abs(back.points).max() < 1e3  # ... so float32 keeps sub-millimetre steps
    np.testing.assert_allclose(back.points.astype(np.float64) + back.offset, true, atol=2e-4)
    np.testing.assert_array_equal(back.colors, cloud.colors)
    np.testing.assert_array_equal(back.intensity, cloud.intensity)


def test_las_max_points_subsample_is_deterministic(tmp_path):
    cloud, _ = _georeferenced(2000)
    write_las(cloud, tmp_path / "c.las")
    a = read_cloud(tmp_path / "c.las", max_points=100, seed=1)
    b = read_cloud(tmp_path / "c.las", max_points=100, seed=1)
    c = read_cloud(tmp_path / "c.las", max_points=100, seed=2)
    assert len(a) == 100 and a.meta["subsampled_from"] == 2000
    np.testing.assert_array_equal(a.points, b.points)
    assert not np.array_equal(a.points, c.points)


def test_las_sample_reads(samples_dir):
    c = read_cloud(samples_dir / "simple.las")
    assert len(c) == 1065 and c.units == "m" and c.colors is not None
    world = c.points.astype(np.float64) + c.offset
    assert 630000 < world[:, 0].min() < world[:, 0].max() < 640000


def test_laz_copc_sample_matches_the_las(samples_dir):
    las = read_cloud(samples_dir / "simple.las")
    laz = read_cloud(samples_dir / "simple.copc.laz")
    assert laz.source_format == "laz" and len(laz) == len(las)

    def world_sorted(c):
        w = np.round((c.points.astype(np.float64) + c.offset) * 100)
        return w[np.lexsort(w.T[::-1])]

    np.testing.assert_array_equal(world_sorted(las), world_sorted(laz))


def test_laz_feet_crs_gives_feet(samples_dir):
    c = read_cloud(samples_dir / "autzen_trim.laz")
    assert c.units == "ft" and len(c) == 110000


def test_las_truncated_mid_record(tmp_path):
    cloud, _ = _georeferenced()
    write_las(cloud, tmp_path / "c.las")
    data = (tmp_path / "c.las").read_bytes()
    with pytest.raises(InvalidInput) as err:
        read_cloud(data[:-7])
    assert err.value.code == "truncated_file"


def test_las_header_count_larger_than_records_is_header_mismatch(tmp_path):
    cloud, _ = _georeferenced(100)
    write_las(cloud, tmp_path / "c.las")
    data = bytearray((tmp_path / "c.las").read_bytes())
    data[107:111] = np.array([5000], "<u4").tobytes()  # legacy point count, LAS 1.2
    with pytest.raises(InvalidInput) as err:
        read_cloud(bytes(data))
    assert err.value.code == "header_mismatch"


def test_las_header_only_is_truncated():
    with pytest.raises(InvalidInput) as err:
        read_cloud(b"LASF" + b"\0" * 100)
    assert err.value.code in ("truncated_file", "corrupt_file")


def test_laz_corrupt_chunk_is_corrupt_not_a_panic(samples_dir):
    """Lazrs panics (BaseException) on garbage; the reader must turn that into InvalidInput."""
    data = bytearray((samples_dir / "autzen_trim.laz").read_bytes())
    rng = np.random.default_rng(0)
    start = 4000
    data[start : start + 20000] = rng.integers(0, 256, 20000, dtype=np.uint8).tobytes()
    with pytest.raises(InvalidInput) as err:
        read_cloud(bytes(data))
    assert err.value.code in ("corrupt_file", "truncated_file")


def test_las_absurd_vlr_count_is_rejected_at_once(tmp_path):
    """Laspy would loop over 2**32 VLRs; the header pre-check refuses first."""
    import time

    cloud, _ = _georeferenced(10)
    write_las(cloud, tmp_path / "c.las")
    data = bytearray((tmp_path / "c.las").read_bytes())
    data[100:104] = b"\xff\xff\xff\xff"  # number of VLRs
    start = time.perf_counter()
    with pytest.raises(InvalidInput) as err:
        read_cloud(bytes(data))
    assert err.value.code == "header_mismatch" and time.perf_counter() - start < 2.0


def test_las_wide_extent_takes_the_float64_route_and_stays_exact(tmp_path):
    """30 km at 1 mm steps exceeds float32's exact-integer range: the reader must not lose it."""
    true = np.array(
        [[500000.0, 4000000.0, 10.0], [530000.0, 4030000.0, 12.5], [515000.123, 4015000.456, 11.0]]
    )
    offset = np.array([500000.0, 4000000.0, 0.0])
    write_las(PointCloud(points=(true - offset).astype(np.float32), offset=offset), tmp_path / "w.las")
    back = read_cloud(tmp_path / "w.las")
    # float32 at +-15 km keeps ~1 mm; the 1 mm grid of the file is the limit
    np.testing.assert_allclose(back.points.astype(np.float64) + back.offset, true, atol=3e-3)


def test_laz_declaring_more_decoded_bytes_than_the_cap_is_too_large(tmp_path):
    cloud, _ = _georeferenced(500)
    write_las(cloud, tmp_path / "c.laz", compress=True)
    with pytest.raises(InvalidInput) as err:
        read_cloud(tmp_path / "c.laz", max_decoded_bytes=500 * 10)  # 500 records of > 10 bytes
    assert err.value.code == "too_large" and "decompressed LAZ" in err.value.message
    assert len(read_cloud(tmp_path / "c.laz", max_decoded_bytes=10**6)) == 500
    write_las(cloud, tmp_path / "c.las")  # uncompressed: memory-mapped, nothing to decode
    assert len(read_cloud(tmp_path / "c.las", max_decoded_bytes=10)) == 500
