"""PLY reader/writer: round trips, byte orders, ascii, meshes, malformed headers."""

import io
import time

import numpy as np
import pytest

from models.errors import InvalidInput
from models.io import read_cloud, read_mesh, write_cloud, write_mesh
from models.structures import Mesh, PointCloud


def _ply(fmt: str, props: list[str], count: int, body: bytes, comments=(), extra_elements="") -> bytes:
    header = ["ply", f"format {fmt} 1.0", *[f"comment {c}" for c in comments], f"element vertex {count}"]
    header += [f"property {p}" for p in props]
    return ("\n".join(header) + "\n" + extra_elements + "end_header\n").encode() + body


def test_ply_cloud_round_trip_keeps_every_attribute(tmp_path, cloud):
    path = tmp_path / "c.ply"
    write_cloud(cloud, path)
    back = read_cloud(path)
    np.testing.assert_array_equal(back.points, cloud.points)
    np.testing.assert_array_equal(back.normals, cloud.normals)
    np.testing.assert_array_equal(back.colors, cloud.colors)
    np.testing.assert_array_equal(back.intensity, cloud.intensity)
    np.testing.assert_array_equal(back.scan_index, cloud.scan_index)
    np.testing.assert_allclose(back.scanner_positions, cloud.scanner_positions)
    assert back.units == "mm" and back.source_format == "ply"


def test_ply_round_trip_keeps_georeferenced_offset(tmp_path):
    offset = np.array([637012.25, 849028.5, 431.0])
    c = PointCloud(points=np.array([[0.001, 0.002, 0.003], [1, 2, 3]], np.float32), offset=offset)
    write_cloud(c, tmp_path / "g.ply")
    back = read_cloud(tmp_path / "g.ply")
    np.testing.assert_allclose(back.points.astype(np.float64) + back.offset, c.points + offset, atol=1e-6)


@pytest.mark.parametrize("endian", ["<", ">"])
def test_ply_binary_both_endians_read_the_same_values(endian):
    rows = np.array(
        [(1.5, -2.0, 3.25, 0.0, 0.0, 1.0, 10, 20, 30), (4.0, 5.0, 6.0, 1.0, 0.0, 0.0, 255, 0, 7)],
        dtype=[
            (n, endian + t)
            for n, t in zip(
                ["x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"],
                ["f4"] * 3 + ["f4"] * 3 + ["u1"] * 3,
            )
        ],
    )
    fmt = "binary_little_endian" if endian == "<" else "binary_big_endian"
    data = _ply(fmt, ["float x", "float y", "float z", "float nx", "float ny", "float nz",
                      "uchar red", "uchar green", "uchar blue"], 2, rows.tobytes())  # fmt: skip
    c = read_cloud(data)
    np.testing.assert_array_equal(c.points, [[1.5, -2.0, 3.25], [4, 5, 6]])
    np.testing.assert_array_equal(c.normals, [[0, 0, 1], [1, 0, 0]])
    np.testing.assert_array_equal(c.colors, [[10, 20, 30], [255, 0, 7]])


def test_ply_ascii_with_intensity_and_units_comment():
    body = b"0 0 0 0.5\n1 2 3 0.25\n"
    c = read_cloud(_ply("ascii", ["float x", "float y", "float z", "float intensity"], 2, body, ["units mm"]))
    np.testing.assert_array_equal(c.points, [[0, 0, 0], [1, 2, 3]])
    np.testing.assert_array_equal(c.intensity, [0.5, 0.25])
    assert c.units == "mm"


def test_ply_units_argument_overrides_the_file():
    body = b"0 0 0\n1 2 3\n"
    c = read_cloud(_ply("ascii", ["float x", "float y", "float z"], 2, body, ["units mm"]), units="ft")
    assert c.units == "ft"


def test_ply_double_coordinates_are_recentred_precisely():
    true = np.array([[636000.123, 849000.456, 400.789], [636001.0, 849001.0, 401.0]])
    rows = np.array([tuple(r) for r in true], dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8")])
    c = read_cloud(_ply("binary_little_endian", ["double x", "double y", "double z"], 2, rows.tobytes()))
    assert np.any(c.offset)
    np.testing.assert_allclose(c.points.astype(np.float64) + c.offset, true, atol=1e-4)


def test_ply_mesh_round_trip_with_vertex_attributes(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    mesh = Mesh(v, f, vertex_attributes={"distance_to_scan": np.array([0.1, 0.2, 0.3, 0.4]),
                                         "label": np.array([1, 2, 3, 4], dtype=np.int32)}, units="mm")  # fmt: skip
    write_mesh(mesh, tmp_path / "m.ply")
    back = read_mesh(tmp_path / "m.ply")
    np.testing.assert_array_equal(back.vertices, v)
    np.testing.assert_array_equal(back.faces, f)
    np.testing.assert_allclose(back.vertex_attributes["distance_to_scan"], [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_array_equal(back.vertex_attributes["label"], [1, 2, 3, 4])
    assert back.units == "mm"
    # the same file read as a cloud gives the vertices
    np.testing.assert_array_equal(read_cloud(tmp_path / "m.ply").points, v.astype(np.float32))


def test_ply_mesh_quads_are_fan_triangulated():
    header = (
        "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
    )
    body = "0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 0 0\n4 0 1 2 3\n3 1 4 2\n"
    mesh = read_mesh((header + body).encode())
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])


def test_ply_binary_ragged_faces_are_read():
    verts = np.zeros(5, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    faces = b"\x04" + np.array([0, 1, 2, 3], "<i4").tobytes() + b"\x03" + np.array([1, 4, 2], "<i4").tobytes()
    header = (
        "ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty float x\nproperty float y\n"
        "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
    )
    mesh = read_mesh(header.encode() + verts.tobytes() + faces)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])


def test_ply_vertex_before_other_elements_is_found_after_a_list_element():
    header = (
        "ply\nformat binary_little_endian 1.0\nelement face 1\nproperty list uchar int vertex_indices\n"
        "element vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    )
    face = b"\x03" + np.array([0, 1, 2], "<i4").tobytes()
    verts = np.array([(1, 2, 3), (4, 5, 6), (7, 8, 9)], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    c = read_cloud(header.encode() + face + verts.tobytes())
    np.testing.assert_array_equal(c.points[:, 0], [1, 4, 7])


def _xyz_rows(n: int) -> bytes:
    return np.arange(n * 3, dtype="<f4").tobytes()


XYZ = ["float x", "float y", "float z"]


def test_ply_truncated_inside_a_row_is_truncated_file():
    data = _ply("binary_little_endian", XYZ, 10, _xyz_rows(10))[:-5]
    with pytest.raises(InvalidInput) as err:
        read_cloud(data)
    assert err.value.code == "truncated_file"


def test_ply_header_promising_more_whole_rows_is_header_mismatch():
    with pytest.raises(InvalidInput) as err:
        read_cloud(_ply("binary_little_endian", XYZ, 10, _xyz_rows(6)))
    assert err.value.code == "header_mismatch"


def test_ply_header_promising_fewer_rows_is_header_mismatch():
    with pytest.raises(InvalidInput) as err:
        read_cloud(_ply("binary_little_endian", XYZ, 4, _xyz_rows(6)))
    assert err.value.code == "header_mismatch"


@pytest.mark.parametrize("count", ["-5", "999999999999999", "12abc"])
def test_ply_negative_or_huge_counts_are_rejected_before_allocating(count):
    data = _ply("binary_little_endian", XYZ, 0, _xyz_rows(2)).replace(b"vertex 0", f"vertex {count}".encode())
    start = time.perf_counter()
    with pytest.raises(InvalidInput) as err:
        read_cloud(data)
    assert time.perf_counter() - start < 1.0
    assert err.value.code in ("header_mismatch", "corrupt_file")


def test_ply_ascii_with_missing_rows_is_header_mismatch():
    with pytest.raises(InvalidInput) as err:
        read_cloud(_ply("ascii", XYZ, 5, b"0 0 0\n1 1 1\n"))
    assert err.value.code in ("header_mismatch", "truncated_file")


def test_ply_without_end_header_is_truncated():
    with pytest.raises(InvalidInput) as err:
        read_cloud(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n")
    assert err.value.code == "truncated_file"


def test_ply_zero_vertices_is_no_points():
    with pytest.raises(InvalidInput) as err:
        read_cloud(_ply("binary_little_endian", XYZ, 0, b""))
    assert err.value.code == "no_points"


def test_ply_cloud_has_no_faces_for_read_mesh():
    with pytest.raises(InvalidInput) as err:
        read_mesh(_ply("binary_little_endian", XYZ, 2, _xyz_rows(2)))
    assert err.value.code == "no_faces"


def test_ply_face_indices_out_of_range_is_corrupt():
    header = (
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    with pytest.raises(InvalidInput) as err:
        read_mesh((header + "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n").encode())
    assert err.value.code == "corrupt_file"


def test_ply_nan_rows_are_dropped_and_counted():
    rows = np.array([[0, 0, 0], [np.nan, 1, 1], [1, np.inf, 1], [2, 2, 2]], dtype="<f4")
    c = read_cloud(_ply("binary_little_endian", XYZ, 4, rows.tobytes()))
    assert len(c) == 2 and c.meta["dropped_non_finite"] == 2


def test_ply_all_nan_is_all_non_finite():
    rows = np.full((3, 3), np.nan, dtype="<f4")
    with pytest.raises(InvalidInput) as err:
        read_cloud(_ply("binary_little_endian", XYZ, 3, rows.tobytes()))
    assert err.value.code == "all_non_finite"


def test_ply_writer_output_parses_with_plyfile(tmp_path, cloud):
    """An independent parser agrees with what we write."""
    plyfile = pytest.importorskip("plyfile")
    write_cloud(cloud, tmp_path / "c.ply")
    data = plyfile.PlyData.read(str(tmp_path / "c.ply"))
    np.testing.assert_array_equal(data["vertex"]["x"], cloud.points[:, 0])
    np.testing.assert_array_equal(data["vertex"]["red"], cloud.colors[:, 0])


def test_ply_reads_plyfile_written_big_endian_mesh():
    plyfile = pytest.importorskip("plyfile")
    v = np.array([(0, 0, 0), (1, 0, 0), (0, 1, 0)], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    f = np.array([([0, 1, 2],)], dtype=[("vertex_indices", "i4", (3,))])
    buf = io.BytesIO()
    plyfile.PlyData([plyfile.PlyElement.describe(v, "vertex"), plyfile.PlyElement.describe(f, "face")],
                    byte_order=">").write(buf)  # fmt: skip
    mesh = read_mesh(buf.getvalue())
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2]])
    np.testing.assert_array_equal(mesh.vertices[1], [1, 0, 0])


def test_ply_ascii_vertices_span_several_parse_chunks(monkeypatch):
    import models.io.ply as ply

    monkeypatch.setattr(ply, "ASCII_CHUNK", 3)
    body = "".join(f"{i} {i} {i}\n" for i in range(10)).encode()
    c = read_cloud(_ply("ascii", XYZ, 10, body))
    np.testing.assert_array_equal(c.points[:, 0], np.arange(10))


def test_ply_ascii_cut_mid_row_is_truncated():
    with pytest.raises(InvalidInput) as err:
        read_cloud(_ply("ascii", XYZ, 3, b"0 0 0\n1 1 1\n2 2"))
    assert err.value.code == "truncated_file"
