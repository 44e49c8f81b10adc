"""E57: scans merged with poses, scanner positions, the XML safety check."""

import struct

import numpy as np
import pytest

from models.errors import InvalidInput
from models.io import read_cloud
from models.io.e57 import E57_DECODED_BYTES_PER_POINT, extract_xml

pye57 = pytest.importorskip("pye57")


def _quaternion_z(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])


def _write_two_scans(path):
    local = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]])
    with pye57.E57(str(path), mode="w") as e57:
        for k, (angle, t) in enumerate([(0.0, [0, 0, 0]), (np.pi / 2, [10.0, 0, 0])]):
            data = {
                "cartesianX": local[:, 0].copy(),
                "cartesianY": local[:, 1].copy(),
                "cartesianZ": local[:, 2].copy(),
                "intensity": np.array([0.1, 0.2, 0.3]) + k,
                "colorRed": np.array([255, 0, 0], dtype=np.uint8),
                "colorGreen": np.array([0, 255, 0], dtype=np.uint8),
                "colorBlue": np.array([0, 0, 255], dtype=np.uint8),
            }
            e57.write_scan_raw(data, rotation=_quaternion_z(angle), translation=np.array(t, dtype=float))
    return local


def test_e57_scans_are_merged_with_their_poses(tmp_path):
    path = tmp_path / "two.e57"
    local = _write_two_scans(path)
    c = read_cloud(path)
    assert c.source_format == "e57" and c.units == "m" and len(c) == 6
    np.testing.assert_allclose(c.points[:3], local, atol=1e-6)
    # scan 1: rotated 90 degrees about z, then moved by +10 in x
    rotated = np.stack([-local[:, 1], local[:, 0], local[:, 2]], axis=1) + [10, 0, 0]
    np.testing.assert_allclose(c.points[3:], rotated, atol=1e-5)
    np.testing.assert_array_equal(c.scan_index, [0, 0, 0, 1, 1, 1])
    np.testing.assert_allclose(c.scanner_positions, [[0, 0, 0], [10, 0, 0]], atol=1e-6)
    np.testing.assert_array_equal(c.colors[:3], [[255, 0, 0], [0, 255, 0], [0, 0, 255]])
    np.testing.assert_allclose(c.intensity[3:], [1.1, 1.2, 1.3], atol=1e-6)


def test_e57_from_bytes_equals_from_path(tmp_path):
    path = tmp_path / "two.e57"
    _write_two_scans(path)
    np.testing.assert_array_equal(read_cloud(path.read_bytes()).points, read_cloud(path).points)


def test_e57_sample_reads(samples_dir):
    c = read_cloud(samples_dir / "bunnyInt32.e57")
    assert len(c) == 30571 and c.scanner_positions.shape == (1, 3)
    extent = c.points.max(0) - c.points.min(0)
    assert 0.05 < extent.max() < 0.5  # a ~15 cm bunny, in metres


def _e57_with_xml(xml: bytes) -> bytes:
    """A minimal E57 container: 48-byte header page + XML, 1020-byte payload pages with CRC slots."""
    header_page = bytearray(1024)
    payload = bytearray()
    for start in range(0, len(xml), 1020):
        chunk = xml[start : start + 1020]
        payload += chunk.ljust(1020, b" ") + b"\0\0\0\0"
    total = 1024 + len(payload)
    struct.pack_into("<8sIIQQQQ", header_page, 0, b"ASTM-E57", 1, 0, total, 1024, len(xml), 1024)
    return bytes(header_page) + bytes(payload)


def test_e57_xml_extraction_strips_page_crcs():
    xml = b"<e57Root>" + b"x" * 3000 + b"</e57Root>"
    assert extract_xml(_e57_with_xml(xml)) == xml


def test_e57_external_entity_is_refused_before_pye57_sees_it():
    xml = (
        b'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>'
        b'<e57Root xmlns="http://www.astm.org/COMMIT/E57/2010-e57-v1.0">&xxe;</e57Root>'
    )
    with pytest.raises(InvalidInput) as err:
        read_cloud(_e57_with_xml(xml))
    assert err.value.code == "unsafe_file"


def test_e57_entity_expansion_bomb_is_refused():
    xml = b'<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaa"><!ENTITY b "&a;&a;&a;">]><r>&b;</r>'
    with pytest.raises(InvalidInput) as err:
        read_cloud(_e57_with_xml(xml))
    assert err.value.code == "unsafe_file"


def test_e57_broken_xml_is_corrupt():
    with pytest.raises(InvalidInput) as err:
        read_cloud(_e57_with_xml(b"<e57Root><unclosed></e57Root>"))
    assert err.value.code == "corrupt_file"


def test_e57_truncated_file_is_truncated(samples_dir):
    data = (samples_dir / "bunnyInt32.e57").read_bytes()
    with pytest.raises(InvalidInput) as err:
        read_cloud(data[: len(data) // 2])
    assert err.value.code == "truncated_file"


def test_e57_header_only_is_truncated():
    with pytest.raises(InvalidInput) as err:
        read_cloud(b"ASTM-E57" + b"\0" * 20)
    assert err.value.code == "truncated_file"


def test_e57_declaring_more_points_than_the_decoded_cap_is_too_large(tmp_path):
    path = tmp_path / "two.e57"
    _write_two_scans(path)  # 6 points
    per_point = E57_DECODED_BYTES_PER_POINT
    with pytest.raises(InvalidInput) as err:
        read_cloud(path, max_decoded_bytes=5 * per_point)
    assert err.value.code == "too_large" and "decoded E57" in err.value.message
    assert len(read_cloud(path, max_decoded_bytes=6 * per_point)) == 6


def test_gridded_e57_empty_cells_become_no_return_directions_in_the_common_frame(tmp_path):
    step = np.radians(0.5)
    az = np.radians(-5) + step * np.arange(30)
    el = np.radians(-6) + step * np.arange(20)
    a, e = np.meshgrid(az, el, indexing="ij")
    col, row = np.meshgrid(np.arange(30), np.arange(20), indexing="ij")
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1).reshape(-1, 3)
    local = d * (2.0 / d[:, :1])  # a wall at x = 2 with a window the scanner saw nothing through
    hit = ~((np.abs(local[:, 1]) < 0.05) & (np.abs(local[:, 2]) < 0.04))
    data = {
        "cartesianX": local[hit, 0].copy(),
        "cartesianY": local[hit, 1].copy(),
        "cartesianZ": local[hit, 2].copy(),
        "rowIndex": row.ravel()[hit].astype(np.int32),
        "columnIndex": col.ravel()[hit].astype(np.int32),
    }
    path = tmp_path / "gridded.e57"
    with pye57.E57(str(path), mode="w") as e57:
        e57.write_scan_raw(data, rotation=_quaternion_z(np.pi / 2), translation=np.array([5.0, 0, 1]))
    c = read_cloud(path)
    assert c.meta["no_return_model"] == "spherical"
    missing = ~hit
    assert 0 < c.meta["no_return_directions"] == int(missing.sum())
    turn = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # +90 degrees about z, column vectors
    got = {tuple(np.round(x, 4)) for x in c.no_return_directions.astype(np.float64)}
    want = {tuple(np.round(x, 4)) for x in d[missing] @ turn.T}
    assert got == want


def test_a_gridded_e57_scan_too_small_to_fit_still_reads(tmp_path):
    data = {
        "cartesianX": np.array([1.0, 2.0, 3.0]),
        "cartesianY": np.array([0.0, 0.5, 1.0]),
        "cartesianZ": np.array([0.2, 0.1, 0.0]),
        "rowIndex": np.array([0, 5, 9], np.int32),
        "columnIndex": np.array([0, 3, 7], np.int32),
    }
    path = tmp_path / "tiny.e57"
    with pye57.E57(str(path), mode="w") as e57:
        e57.write_scan_raw(data)
    c = read_cloud(path)
    assert len(c) == 3 and c.no_return_directions is None and c.meta["no_return_grid_refused"] == [0]
