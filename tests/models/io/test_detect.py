"""Format detection by content, extension only as a hint."""

import numpy as np
import pytest

from models.errors import InvalidInput
from models.io import detect_format


@pytest.mark.parametrize(
    ("head", "expected"),
    [
        (b"ply\nformat ascii 1.0\n", "ply"),
        (b"LASF" + b"\0" * 100 + b"\x03" + b"\0" * 10, "las"),
        (b"LASF" + b"\0" * 100 + b"\x83" + b"\0" * 10, "laz"),
        (b"ASTM-E57\x01\0\0\0", "e57"),
        (b"\x93NUMPY\x01\x00", "npy"),
        (b"glTF\x02\0\0\0", "glb"),
        (b"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n", "pcd"),
        (b"VERSION .5\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\n", "pcd"),
        (b"OFF\n8 12 0\n", "off"),
        (b"solid cube\n  facet normal 0 0 1\n", "stl"),
        (b"# obj\nv 0 0 0\nv 1 0 0\nf 1 2 3\n", "obj"),
        (b"2\n1\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n1 2 3 0.5\n", "ptx"),
        (b"3\n1 2 3 0 10 20 30\n4 5 6 0 10 20 30\n", "pts"),
        (b"x,y,z\n1,2,3\n4,5,6\n", "xyz"),
        (b"1 2 3\n4 5 6\n", "xyz"),
    ],
)
def test_detect_format_by_content(head, expected):
    assert detect_format(head) == expected


def test_detect_binary_pcd_header_followed_by_binary_data():
    head = b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nDATA binary\n" + np.random.default_rng(0).bytes(500)
    assert detect_format(head) == "pcd"


def test_detect_binary_stl_by_its_size_formula():
    head = b"\0" * 80 + np.array([2], "<u4").tobytes() + b"\1" * 100
    assert detect_format(head, size=84 + 2 * 50) == "stl"


def test_detect_content_wins_over_a_wrong_extension():
    assert detect_format(b"ply\nformat ascii 1.0\n", "scan.xyz") == "ply"
    assert detect_format(b"1 2 3\n4 5 6\n", "scan.ply") == "xyz"


def test_detect_count_line_then_rows_is_pts_even_when_named_xyz():
    head = b"2\n1 2 3 4\n5 6 7 8\n"
    assert detect_format(head) == "pts"
    assert detect_format(head, "scan.xyz") == "pts"


def test_detect_garbage_is_unrecognised():
    with pytest.raises(InvalidInput) as err:
        detect_format(np.random.default_rng(1).bytes(1000))
    assert err.value.code == "unrecognised_format"


def test_detect_prose_is_unrecognised():
    with pytest.raises(InvalidInput) as err:
        detect_format(b"Dear customer,\nplease find the scan attached.\n")
    assert err.value.code == "unrecognised_format"


@pytest.mark.parametrize(
    ("head", "name"),
    [
        (b"ISO-10303-21;\nHEADER;\n", "part.step"),
        (b"Kaydara FBX Binary  \0", "x.fbx"),
        (b"\x00\x01\x02binary", "scan.fls"),
        (b'{"asset": {"version": "2.0"}}', "m.gltf"),
    ],
)
def test_detect_known_but_unsupported_formats(head, name):
    with pytest.raises(InvalidInput) as err:
        detect_format(head, name)
    assert err.value.code == "unsupported_format"
