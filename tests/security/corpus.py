"""The hostile-file corpus (issue table row 4): small synthetic files, each named for what it tries.

Each entry is ``name -> bytes``; the file name's extension is what the client claims. Built in
memory, deterministic, a few kB each (the "header promises 10^9 points" files carry no such body).
"""

from __future__ import annotations

import json
import struct

import numpy as np

from tests.reliability.harness import scan_bytes


def _ascii_ply(points) -> bytes:
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    header = f"ply\nformat ascii 1.0\nelement vertex {len(points)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    return header.encode() + "".join(f"{x} {y} {z}\n" for x, y, z in points).encode()


def _binary_ply_header(count: str) -> bytes:
    return (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {count}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    ).encode()


def _las_header(point_count: int, *, version=(1, 2), fmt: int = 0, compressed: bool = False) -> bytes:
    """A LAS 1.2 public header block (227 bytes) that claims ``point_count`` points, and no points."""
    header = bytearray(227)
    header[0:4] = b"LASF"
    header[24], header[25] = version
    struct.pack_into("<H", header, 94, 227)  # header size
    struct.pack_into("<I", header, 96, 227)  # offset to point data
    struct.pack_into("<I", header, 100, 0)  # number of VLRs
    header[104] = fmt | (0x80 if compressed else 0)
    struct.pack_into("<H", header, 105, 20)  # point record length
    struct.pack_into("<I", header, 107, min(point_count, 2**32 - 1))
    struct.pack_into("<ddd", header, 131, 0.01, 0.01, 0.01)  # scale
    struct.pack_into("<dddddd", header, 179, 1, 0, 1, 0, 1, 0)  # max/min x, y, z
    return bytes(header)


def _e57_with_xml(xml: bytes) -> bytes:
    """A minimal E57 container: 48-byte header page + XML in 1020-byte payload pages (CRC slots zero)."""
    header_page = bytearray(1024)
    payload = bytearray()
    for start in range(0, len(xml), 1020):
        payload += xml[start : start + 1020].ljust(1020, b" ") + b"\0\0\0\0"
    struct.pack_into(
        "<8sIIQQQQ", header_page, 0, b"ASTM-E57", 1, 0, 1024 + len(payload), 1024, len(xml), 1024
    )
    return bytes(header_page) + bytes(payload)


XXE = (
    b'<?xml version="1.0"?><!DOCTYPE e57Root [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>'
    b'<e57Root xmlns="http://www.astm.org/COMMIT/E57/2010-e57-v1.0">&xxe;</e57Root>'
)
LAUGHS = (
    b'<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">'
    + b"".join(
        f'<!ENTITY lol{i} "{("&lol" + str(i - 1) + ";") * 10 if i > 1 else "&lol;" * 10}">'.encode()
        for i in range(1, 10)
    )
    + b"]><e57Root>&lol9;</e57Root>"
)


def _glb(document: dict, blob: bytes = b"") -> bytes:
    """A GLB container around ``document`` (and a BIN chunk when ``blob`` is given)."""
    text = json.dumps(document).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    chunks = struct.pack("<I4s", len(text), b"JSON") + text
    if blob:
        chunks += struct.pack("<I4s", len(blob), b"BIN\x00") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


#: a triangle whose positions accessor declares 2**31 vertices with no buffer view (zeros)
GLB_ZERO_ACCESSOR_BOMB = {
    "asset": {"version": "2.0"},
    "scenes": [{"nodes": [0]}],
    "nodes": [{"mesh": 0}],
    "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
    "accessors": [
        {"componentType": 5126, "count": 2**31, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 1]}
    ],
}


def corpus() -> dict[str, bytes]:
    rng = np.random.default_rng(7)
    good = scan_bytes(400)
    garbage = rng.integers(0, 256, 4096, dtype=np.uint8).tobytes()
    line = np.stack([np.linspace(0, 1, 400)] * 3, axis=1)
    plane = np.c_[rng.random((400, 2)), np.zeros(400)]
    files = {
        "truncated_binary.ply": good[: len(good) // 2],
        "header_only.ply": good[: good.index(b"end_header\n") + 11],
        "promises_1e9_points.ply": _binary_ply_header("1000000000") + b"\0" * 1200,
        "promises_50M_points.ply": _binary_ply_header("50000000") + b"\0" * 1200,
        "negative_count.ply": _binary_ply_header("-5") + b"\0" * 120,
        "huge_count.ply": _binary_ply_header("99999999999999999999") + b"\0" * 120,
        "nan_inf.ply": _ascii_ply([[float("nan"), 0, 0], [float("inf"), 1, 1], [0, float("-inf"), 2]] * 100),
        "all_nan.ply": _ascii_ply([[float("nan")] * 3] * 50),
        "zero_points.ply": _ascii_ply(np.zeros((0, 3))),
        "one_point.ply": _ascii_ply([[1, 2, 3]]),
        "two_points.ply": _ascii_ply([[1, 2, 3], [4, 5, 6]]),
        "identical.ply": _ascii_ply([[1, 2, 3]] * 400),
        "collinear.ply": _ascii_ply(line),
        "coplanar.ply": _ascii_ply(plane),
        "ply_named.las": good,
        "ply_named.e57": good,
        "empty.ply": b"",
        "las_promises_4e9_points.las": _las_header(2**32 - 1),
        "laz_bomb.laz": _las_header(2**32 - 1, compressed=True) + garbage,
        "las_bad_version.las": _las_header(10, version=(9, 9)),
        "e57_external_entity.e57": _e57_with_xml(XXE),
        "e57_billion_laughs.e57": _e57_with_xml(LAUGHS),
        "e57_huge_xml_length.e57": _e57_with_xml(b"<e57Root/>")[:24]
        + struct.pack("<QQQ", 2048, 1024, 2**40)
        + b"\0" * 2000,
        "pcd_promises_1e9.pcd": b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1000000000\n"
        b"HEIGHT 1\nPOINTS 1000000000\nDATA binary\n" + b"\0" * 1200,
        "pcd_compressed_bomb.pcd": b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1000\n"
        b"HEIGHT 1\nPOINTS 1000\nDATA binary_compressed\n" + struct.pack("<II", 100, 2**31) + garbage[:100],
        "npy_huge_shape.npy": b"\x93NUMPY\x01\x00v\x00{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000, 3), }".ljust(
            118
        )
        + b"\n"
        + b"\0" * 120,
        "npy_object_pickle.npy": b"\x93NUMPY\x01\x00v\x00{'descr': '|O', 'fortran_order': False, 'shape': (3,), }".ljust(
            118
        )
        + b"\n"
        + b"\x80\x04\x95",
        "glb_zero_accessor_bomb.glb": _glb(GLB_ZERO_ACCESSOR_BOMB),
        "glb_draco_required.glb": _glb(
            {**GLB_ZERO_ACCESSOR_BOMB, "accessors": [], "extensionsRequired": ["KHR_draco_mesh_compression"]}
        ),
        "xyz_text_garbage.xyz": b"1 2 three\n4 5\n\x00\x01\x02\n" * 20,
    }
    for ext in ("ply", "pcd", "xyz", "pts", "ptx", "las", "laz", "e57", "npy", "bin"):
        files[f"garbage.{ext}"] = garbage
    return files
