"""PCD: ascii, binary, binary_compressed, legacy headers, organised clouds."""

import io
from pathlib import Path

import numpy as np
import pytest

from models.errors import InvalidInput
from models.io import read_cloud
from models.io.lzf import lzf_compress_literal
from models.io.pcd import pcd_header, write_pcd
from models.structures import PointCloud


def _pcd_bytes(cloud: PointCloud, mode: str) -> bytes:
    buf = io.BytesIO()
    write_pcd(cloud, buf, mode)
    return buf.getvalue()


def _compressed(rows: np.ndarray, height: int = 1) -> bytes:
    """binary_compressed: columns (struct of arrays) in a literal-only LZF stream."""
    columns = b"".join(np.ascontiguousarray(rows[n]).tobytes() for n in rows.dtype.names)
    packed = lzf_compress_literal(columns)
    sizes = np.array([len(packed), len(columns)], dtype="<u4").tobytes()
    return pcd_header(rows.dtype, len(rows), "binary_compressed", height) + sizes + packed


@pytest.mark.parametrize("mode", ["ascii", "binary"])
def test_pcd_round_trip(mode, cloud):
    back = read_cloud(_pcd_bytes(cloud, mode))
    assert back.source_format == "pcd" and back.meta["pcd_data"] == mode
    np.testing.assert_allclose(back.points, cloud.points, rtol=1e-6)
    np.testing.assert_allclose(back.normals, cloud.normals, rtol=1e-6)
    np.testing.assert_array_equal(back.colors, cloud.colors)
    assert back.units == "m"  # PCD has no unit field: PCL's metres


def test_pcd_binary_compressed_round_trip(cloud):
    rows = np.empty(len(cloud), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    for j, n in enumerate("xyz"):
        rows[n] = cloud.points[:, j]
    c = cloud.colors.astype(np.uint32)
    rows["rgb"] = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    back = read_cloud(_compressed(rows))
    np.testing.assert_array_equal(back.points, cloud.points)
    np.testing.assert_array_equal(back.colors, cloud.colors)


def test_pcd_organised_cloud_nans_are_dropped_and_counted():
    w, h = 4, 3
    rows = np.zeros(w * h, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    rows["x"] = np.arange(w * h)
    rows["z"][::3] = np.nan
    back = read_cloud(_compressed(rows, height=h))
    assert len(back) == 8 and back.meta["dropped_non_finite"] == 4
    assert back.meta["organized"] == [w, h]


def test_pcd_legacy_v5_header_without_count_and_viewpoint():
    data = (
        b"# .PCD v.5 - Point Cloud Data file format\nVERSION .5\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
        b"WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n0.5 1.5 2.5\n3 4 5\n"
    )
    c = read_cloud(data)
    np.testing.assert_array_equal(c.points, [[0.5, 1.5, 2.5], [3, 4, 5]])
    assert c.scanner_positions is None


def test_pcd_viewpoint_becomes_scanner_position():
    data = _pcd_bytes(PointCloud(points=np.ones((3, 3), np.float32)), "ascii").replace(
        b"VIEWPOINT 0 0 0 1 0 0 0", b"VIEWPOINT 1 2 3 1 0 0 0"
    )
    c = read_cloud(data)
    np.testing.assert_array_equal(c.scanner_positions, [[1, 2, 3]])
    np.testing.assert_array_equal(c.scan_index, [0, 0, 0])


def test_pcd_real_compressed_sample(samples_dir):
    c = read_cloud(samples_dir / "milk.pcd")
    assert len(c) == 13704 and c.meta["pcd_data"] == "binary_compressed"
    # a table-top Kinect segment: ~10-30 cm across, ~0.7-1 m from the sensor
    extent = c.points.max(0) - c.points.min(0)
    assert 0.05 < extent.max() < 0.5 and 0.5 < float(np.median(c.points[:, 2])) < 1.2


def test_pcd_real_colour_sample(samples_dir):
    plain = read_cloud(samples_dir / "milk.pcd")
    colour = read_cloud(samples_dir / "milk_color.pcd")
    np.testing.assert_array_equal(plain.points, colour.points)
    assert colour.colors is not None and colour.colors.std() > 0


def test_pcd_real_binary_sample_with_normals_in_mm(samples_dir):
    c = read_cloud(samples_dir / "4096_obj_06.pcd", units="mm")
    assert len(c) == 4096 and c.units == "mm" and c.normals is not None
    np.testing.assert_allclose(np.linalg.norm(c.normals, axis=1), 1.0, atol=1e-3)


def test_pcd_binary_short_by_whole_rows_is_header_mismatch(cloud):
    data = _pcd_bytes(cloud, "binary")
    row = 3 * 4 + 3 * 4 + 4
    with pytest.raises(InvalidInput) as err:
        read_cloud(data[: -row * 5])
    assert err.value.code == "header_mismatch"


def test_pcd_binary_cut_mid_row_is_truncated(cloud):
    with pytest.raises(InvalidInput) as err:
        read_cloud(_pcd_bytes(cloud, "binary")[:-3])
    assert err.value.code == "truncated_file"


def test_pcd_points_disagreeing_with_width_height_is_header_mismatch(cloud):
    data = _pcd_bytes(cloud, "binary").replace(b"POINTS 200", b"POINTS 150")
    with pytest.raises(InvalidInput) as err:
        read_cloud(data)
    assert err.value.code == "header_mismatch"


def test_pcd_compressed_size_lie_is_caught(cloud):
    rows = np.zeros(10, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    data = bytearray(_compressed(rows))
    start = data.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    data[start + 4 : start + 8] = np.array([10**9], "<u4").tobytes()  # uncompressed size lies
    with pytest.raises(InvalidInput) as err:
        read_cloud(bytes(data))
    assert err.value.code == "header_mismatch"


def test_pcd_compressed_stream_garbage_is_corrupt():
    rows = np.zeros(10, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    data = bytearray(_compressed(rows))
    data[-40:] = b"\xff" * 40  # back-references before the start of the output
    with pytest.raises(InvalidInput) as err:
        read_cloud(bytes(data))
    assert err.value.code == "corrupt_file"


def _lzf_zeros(n: int) -> bytes:
    """An LZF stream of ``n`` zero bytes: one literal, then 264-byte back-references at distance 1."""
    out, made = bytearray([0, 0]), 1
    while made < n:
        length = min(264, n - made)
        if length < 3:
            out += bytes([length - 1]) + b"\0" * length
        elif length <= 8:
            out += bytes([(length - 2) << 5, 0])
        else:
            out += bytes([7 << 5, length - 9, 0])
        made += length
    return bytes(out)


def test_pcd_compressed_over_max_bytes_is_too_large():
    rows = np.zeros(1000, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    packed = _lzf_zeros(12000)
    sizes = np.array([len(packed), 12000], dtype="<u4").tobytes()
    data = pcd_header(rows.dtype, 1000, "binary_compressed") + sizes + packed
    assert len(read_cloud(data)) == 1000  # a valid file ...
    with pytest.raises(InvalidInput) as err:
        read_cloud(data, max_bytes=len(data) + 100)  # ... whose 12 kB of columns exceed the limit
    assert err.value.code == "too_large"


def test_pcd_unknown_data_mode_is_unsupported():
    data = _pcd_bytes(PointCloud(points=np.ones((2, 3), np.float32)), "ascii").replace(
        b"DATA ascii", b"DATA zstd"
    )
    with pytest.raises(InvalidInput) as err:
        read_cloud(data)
    assert err.value.code == "unsupported_format"


def test_pcd_organised_cloud_with_a_viewpoint_keeps_its_nan_pixels_as_camera_directions():
    w, h, f = 32, 24, 30.0
    u, v = np.meshgrid(np.arange(w), np.arange(h))  # row-major pixels
    rays = np.stack([(u.ravel() - 15.5) / f, (v.ravel() - 11.5) / f, np.ones(w * h)], axis=1)
    xyz = rays * 1.5  # a wall at z = 1.5 ...
    hole = (u.ravel() > 20) & (v.ravel() < 8)  # ... with a hole the camera saw nothing through
    xyz[hole] = np.nan
    rows = np.zeros(w * h, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    for j, n in enumerate("xyz"):
        rows[n] = xyz[:, j]
    back = read_cloud(_compressed(rows, height=h))
    assert back.meta["no_return_model"] == "pinhole" and back.meta["no_return_directions"] == int(hole.sum())
    expected = rays[hole] / np.linalg.norm(rays[hole], axis=1, keepdims=True)
    np.testing.assert_allclose(back.no_return_directions, expected, atol=1e-4)


#: PCL's organised Kinect frame, from the shared data set beside the repository (not shipped)
MILK_FRAME = (
    Path(__file__).resolve().parents[4] / "shared/data/pointclouds/pcl/milk_cartoon_all_small_clorox.pcd"
)


@pytest.mark.skipif(not MILK_FRAME.exists(), reason="the shared PCL data set is not beside the repository")
def test_a_real_kinect_frames_nan_pixels_fit_one_pinhole_camera():
    frame = read_cloud(MILK_FRAME)
    assert frame.meta["no_return_model"] == "pinhole" and "no_return_grid_refused" not in frame.meta
    assert frame.meta["no_return_directions"] == frame.meta["dropped_non_finite"] > 0
