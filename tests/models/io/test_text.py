"""XYZ/CSV tables, Leica PTS and PTX."""

import numpy as np
import pytest

from models.errors import InvalidInput
from models.io import read_cloud, write_cloud


def test_xyz_round_trip_with_header_line(tmp_path, cloud):
    write_cloud(cloud, tmp_path / "c.xyz")
    back = read_cloud(tmp_path / "c.xyz")
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-6)
    np.testing.assert_allclose(back.normals, cloud.normals, atol=1e-6)
    np.testing.assert_array_equal(back.colors, cloud.colors)
    np.testing.assert_allclose(back.intensity, cloud.intensity, atol=1e-6)
    assert back.units == "mm"  # from the "# units mm" comment the writer emits


def test_xyz_round_trip_keeps_georeferenced_precision(tmp_path):
    from models.structures import PointCloud

    true = np.array([[636000.001, 849000.002, 400.003], [636010.5, 849020.25, 410.125]])
    c = PointCloud(
        points=(true - [636000, 849000, 400]).astype(np.float32), offset=np.array([636000.0, 849000, 400])
    )
    write_cloud(c, tmp_path / "g.xyz")
    back = read_cloud(tmp_path / "g.xyz")
    np.testing.assert_allclose(back.points.astype(np.float64) + back.offset, true, atol=1e-3)


def test_csv_with_named_header_maps_columns_by_name():
    data = b"Z,Y,X,Red,Green,Blue\n3,2,1,10,20,30\n6,5,4,40,50,60\n"
    c = read_cloud(data)
    np.testing.assert_array_equal(c.points, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(c.colors, [[10, 20, 30], [40, 50, 60]])
    assert c.meta["delimiter"] == ","


def test_semicolon_table_with_decimal_commas():
    c = read_cloud(b"1,5;2,25;3,0\n4,0;5,5;6,75\n")
    np.testing.assert_allclose(c.points, [[1.5, 2.25, 3.0], [4.0, 5.5, 6.75]])


def test_six_column_table_detects_normals_versus_colours():
    normals = read_cloud(b"0 0 0 0 0 1\n1 1 1 1 0 0\n2 2 2 0 1 0\n")
    assert normals.normals is not None and normals.colors is None
    colours = read_cloud(b"0 0 0 255 0 12\n1 1 1 3 200 0\n2 2 2 7 8 9\n")
    assert colours.colors is not None and colours.normals is None
    np.testing.assert_array_equal(colours.colors[0], [255, 0, 12])


def test_tab_separated_with_comments_and_blank_lines():
    c = read_cloud(b"# exported\n\n1\t2\t3\n\n4\t5\t6\n", format="xyz")
    np.testing.assert_array_equal(c.points, [[1, 2, 3], [4, 5, 6]])


def test_xyz_ragged_row_is_corrupt():
    with pytest.raises(InvalidInput) as err:
        read_cloud(b"1 2 3\n4 5\n7 8 9\n", format="xyz")
    assert err.value.code == "corrupt_file"


def test_xyz_cut_in_the_last_row_is_truncated():
    with pytest.raises(InvalidInput) as err:
        read_cloud(b"1 2 3\n4 5 6\n7 8", format="xyz")
    assert err.value.code == "truncated_file"


def test_xyz_text_words_are_corrupt():
    with pytest.raises(InvalidInput) as err:
        read_cloud(b"x y z\n1 2 3\n4 five 6\n", format="xyz")
    assert err.value.code == "corrupt_file"


def test_xyz_only_comments_is_no_points():
    with pytest.raises(InvalidInput) as err:
        read_cloud(b"# nothing here\n# at all\n", format="xyz")
    assert err.value.code == "no_points"


def test_xyz_nan_rows_dropped_and_counted():
    c = read_cloud(b"1 2 3\nnan 1 1\n4 5 6\n", format="xyz")
    assert len(c) == 2 and c.meta["dropped_non_finite"] == 1


# ----------------------------------------------------------------------------- PTS


def _pts(rows: np.ndarray, count: int | None = None) -> bytes:
    body = "\n".join(" ".join(f"{v:g}" for v in r) for r in rows)
    return f"{len(rows) if count is None else count}\n{body}\n".encode()


def test_pts_round_trip_intensity_and_colour(tmp_path):
    rows = np.array([[1, 2, 3, -1200, 10, 20, 30], [4, 5, 6, 300, 40, 50, 60]], dtype=float)
    path = tmp_path / "a.pts"
    path.write_bytes(_pts(rows))
    c = read_cloud(path)
    assert c.source_format == "pts"
    np.testing.assert_array_equal(c.points, rows[:, :3])
    np.testing.assert_array_equal(c.intensity, rows[:, 3])
    np.testing.assert_array_equal(c.colors, rows[:, 4:])


def test_pts_several_sections_are_concatenated():
    data = _pts(np.array([[1, 2, 3, 0]])) + _pts(np.array([[4, 5, 6, 0], [7, 8, 9, 0]]))
    c = read_cloud(data, format="pts")
    assert len(c) == 3 and c.meta["sections"] == 2


def test_pts_count_larger_than_rows_is_header_mismatch():
    with pytest.raises(InvalidInput) as err:
        read_cloud(_pts(np.array([[1, 2, 3, 0], [4, 5, 6, 0]]), count=5), format="pts")
    assert err.value.code == "header_mismatch"


def test_pts_count_smaller_than_rows_is_header_mismatch():
    with pytest.raises(InvalidInput) as err:
        read_cloud(_pts(np.array([[1, 2, 3, 0], [4, 5, 6, 0], [7, 8, 9, 0]]), count=1), format="pts")
    assert err.value.code == "header_mismatch"


def test_pts_huge_count_rejected_without_reading():
    with pytest.raises(InvalidInput) as err:
        read_cloud(b"900000000000\n1 2 3 0\n", format="pts")
    assert err.value.code == "header_mismatch"


def test_pts_sample_reads(samples_dir):
    c = read_cloud(samples_dir / "autzen.pts", units="ft")
    assert len(c) == 10 and c.units == "ft" and c.colors is not None
    np.testing.assert_allclose(c.points[0].astype(np.float64) + c.offset, [636110.300003, 849345.050003, 512.139999],
                               atol=1e-2)  # fmt: skip


# ----------------------------------------------------------------------------- PTX


def write_ptx(scans) -> bytes:
    """scans: list of (cols, rows, position (3,), matrix (4, 4), points (n, 4+))."""
    out = []
    for cols, rows, position, matrix, pts in scans:
        out.append(f"{cols}\n{rows}\n")
        out.append(" ".join(f"{v:.6f}" for v in position) + "\n")
        for axis in matrix[:3, :3]:
            out.append(" ".join(f"{v:.6f}" for v in axis) + "\n")
        for row in matrix:
            out.append(" ".join(f"{v:.6f}" for v in row) + "\n")
        for p in pts:
            out.append(" ".join(f"{v:.6f}" for v in p) + "\n")
    return "".join(out).encode()


def test_ptx_transforms_scans_and_drops_no_returns():
    rot_z90 = np.array([[0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 1, 0], [10, 20, 30, 1]], dtype=float)
    identity = np.eye(4)
    scan_a = np.array([[1, 0, 0, 0.5], [0, 0, 0, 0.5], [0, 2, 0, 0.5], [0, 0, 3, 0.5]])
    scan_b = np.array([[1, 1, 1, 0.1], [2, 2, 2, 0.2]])
    data = write_ptx([(2, 2, np.array([10, 20, 30]), rot_z90, scan_a), (2, 1, np.zeros(3), identity, scan_b)])
    c = read_cloud(data)
    assert c.source_format == "ptx"
    assert len(c) == 5 and c.meta["dropped_no_return"] == 1
    world = c.points.astype(np.float64) + c.offset
    # row-vector convention: p @ R + t
    np.testing.assert_allclose(world[0], [10, 21, 30], atol=1e-5)
    np.testing.assert_allclose(world[1], [8, 20, 30], atol=1e-5)
    np.testing.assert_allclose(world[2], [10, 20, 33], atol=1e-5)
    np.testing.assert_array_equal(c.scan_index, [0, 0, 0, 1, 1])
    np.testing.assert_allclose(c.scanner_positions.astype(np.float64) + c.offset, [[10, 20, 30], [0, 0, 0]])
    np.testing.assert_allclose(c.intensity, [0.5, 0.5, 0.5, 0.1, 0.2], atol=1e-6)


def test_ptx_sample_with_two_scans_and_transform(samples_dir):
    c = read_cloud(samples_dir / "multiple-and-transform.ptx")
    world = c.points.astype(np.float64) + c.offset
    assert len(c) == 8 and c.meta["scans"] == 2
    # scan 0 is scaled (z * 2) and translated onto scan 1's (identity) copy of the same points
    np.testing.assert_allclose(world[:4], world[4:], atol=0.02)
    np.testing.assert_allclose(world[0], [637012.24, 849028.31, 431.66], atol=0.01)


def test_ptx_colour_sample(samples_dir):
    c = read_cloud(samples_dir / "1.2-with-color.ptx")
    assert len(c) == 1065 and c.colors is not None and c.intensity is not None
    np.testing.assert_array_equal(c.colors[0], [68, 77, 88])


def test_ptx_scan_shorter_than_its_grid_is_header_mismatch():
    data = write_ptx([(3, 3, np.zeros(3), np.eye(4), np.ones((4, 4)))])
    with pytest.raises(InvalidInput) as err:
        read_cloud(data, format="ptx")
    assert err.value.code == "header_mismatch"


def test_ptx_truncated_header_is_truncated_file():
    data = write_ptx([(1, 1, np.zeros(3), np.eye(4), np.ones((1, 4)))])
    with pytest.raises(InvalidInput) as err:
        read_cloud(b"\n".join(data.split(b"\n")[:6]) + b"\n", format="ptx")
    assert err.value.code == "truncated_file"


def test_ptx_all_no_return_is_no_points():
    data = write_ptx([(2, 1, np.zeros(3), np.eye(4), np.zeros((2, 4)))])
    with pytest.raises(InvalidInput) as err:
        read_cloud(data, format="ptx")
    assert err.value.code == "no_points"


def test_ptx_no_return_rows_become_the_directions_the_scanner_fired_into():
    # a 40 x 30 sweep (columns step azimuth, rows elevation) at a wall x = 2 that ends at y = 0.3
    step = np.radians(0.5)
    az = np.radians(-5) + step * np.arange(40)
    el = np.radians(-7) + step * np.arange(30)
    a, e = np.meshgrid(az, el, indexing="ij")  # column-major, as a PTX lists its points
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
    t = 2.0 / d[:, 0]
    local = d * t[:, None]
    hit = local[:, 1] < 0.3
    rows = np.zeros((len(d), 4))
    rows[hit, :3] = local[hit]
    rows[:, 3] = 0.5
    turn = np.array([[0.0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 1, 0], [10, 20, 30, 1]])
    c = read_cloud(write_ptx([(40, 30, np.array([10.0, 20, 30]), turn, rows)]))
    assert len(c) == int(hit.sum()) and c.meta["no_return_directions"] == int((~hit).sum())
    assert c.meta["no_return_model"] == "spherical"
    np.testing.assert_allclose(c.no_return_directions, d[~hit] @ turn[:3, :3], atol=1e-4)
    assert (c.no_return_scan_index == 0).all()


def test_ptx_grid_the_returns_do_not_fit_gives_no_directions():
    rng = np.random.default_rng(0)
    rows = np.zeros((400, 4))
    rows[:300, :3] = rng.normal(size=(300, 3))  # not a sweep: directions in no order
    c = read_cloud(write_ptx([(20, 20, np.zeros(3), np.eye(4), rows)]))
    assert c.no_return_directions is None and c.meta["no_return_grid_refused"] == [0]


def test_a_ptx_written_already_registered_has_its_sweep_centred_on_the_scanner():
    # identity transform, points in the common frame, the scanner's position in the header
    step = np.radians(0.5)
    az = np.radians(-5) + step * np.arange(40)
    el = np.radians(-7) + step * np.arange(30)
    a, e = np.meshgrid(az, el, indexing="ij")
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
    position = np.array([10.0, 20.0, 1.5])
    hit = (d[:, 1] / d[:, 0]) < 0.15
    rows = np.zeros((len(d), 4))
    rows[hit, :3] = position + d[hit] * (2.0 / d[hit, :1])
    c = read_cloud(write_ptx([(40, 30, position, np.eye(4), rows)]))
    assert "no_return_grid_refused" not in c.meta
    np.testing.assert_allclose(c.no_return_directions, d[~hit], atol=1e-4)
