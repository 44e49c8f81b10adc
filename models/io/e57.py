"""ASTM E57 via pye57: every scan, its pose applied, merged into one cloud.

Safety first: pye57 bundles a libE57Format that resolves XML external entities (libE57Format#358),
so the XML section is located from the 48-byte file header, its per-page CRCs are stripped, and
it is parsed with defusedxml (DTDs, entities and external references forbidden) BEFORE the file
is handed to pye57. A file whose XML declares a DTD or entity is ``unsafe_file``.

E57 is metres by definition (ASTM E2807). Each scan's pose (rotation quaternion + translation)
maps its points into the common frame; the pose translation is that scan's scanner position and
``scan_index`` records which scan saw each point. Invalid points (``cartesianInvalidState``)
are skipped by pye57; spherical scans are converted to cartesian by pye57. A gridded scan (row
and column indices) has its empty cells recovered as no-return directions (``models.io.grid``).
"""

from __future__ import annotations

import contextlib
import os
import struct
import tempfile
from pathlib import Path

import numpy as np

from models.errors import InvalidInput
from models.io.builder import CloudBuilder, resolve_units
from models.io.grid import MAX_GRID_CELLS, NoReturnCollector
from models.io.source import Source, check_size
from models.structures import PointCloud

_HEADER = struct.Struct("<8sIIQQQQ")  # signature, major, minor, length, xml offset, xml length, page size


def _bad(message: str, code: str = "corrupt_file") -> InvalidInput:
    return InvalidInput(f"E57: {message}", code=code)


def extract_xml(buffer) -> bytes:
    """The XML section of an E57 file, page CRCs removed."""
    if len(buffer) < _HEADER.size:
        raise _bad("the file ends inside the 48-byte header", "truncated_file")
    signature, _major, _minor, length, xml_offset, xml_length, page = _HEADER.unpack_from(bytes(buffer[:48]))
    if signature != b"ASTM-E57":
        raise _bad("bad signature", "unrecognised_format")
    if page != 1024:
        raise _bad(f"unsupported page size {page}")
    if length != len(buffer):
        code = "truncated_file" if length > len(buffer) else "corrupt_file"
        raise _bad(f"header says {length} bytes, the file has {len(buffer)}", code)
    payload = page - 4
    if xml_length > len(buffer) or xml_offset >= len(buffer):
        raise _bad("the XML section lies outside the file", "corrupt_file")
    out = bytearray()
    pos = xml_offset
    while len(out) < xml_length:
        page_start = (pos // page) * page
        within = pos - page_start
        if within >= payload:  # pointing at a CRC: skip to the next page
            pos = page_start + page
            continue
        take = min(payload - within, xml_length - len(out))
        if pos + take > len(buffer):
            raise _bad("the XML section runs past the end of the file", "truncated_file")
        out += bytes(buffer[pos : pos + take])
        pos += take
    return bytes(out)


def check_xml(xml: bytes) -> None:
    """Parse with defusedxml; DTDs/entities/external references -> ``unsafe_file``."""
    import defusedxml
    from defusedxml.ElementTree import ParseError, fromstring

    try:
        fromstring(xml, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except (
        defusedxml.DTDForbidden,
        defusedxml.EntitiesForbidden,
        defusedxml.ExternalReferenceForbidden,
    ) as exc:
        raise _bad(
            f"the XML section declares a DTD or entities ({type(exc).__name__})", "unsafe_file"
        ) from exc
    except ParseError as exc:
        raise _bad(f"the XML section is not well-formed ({exc})") from exc


#: bytes allocated per point: pye57's float64 x, y, z, intensity and three colour channels, and
#: for a gridded scan its 16-bit row and column indices and the no-return recovery's copies of them
E57_DECODED_BYTES_PER_POINT = 7 * 8 + 2 * 2 + 20


def read_e57(source: Source, *, max_points=None, units=None, seed=0, max_bytes=None) -> PointCloud:
    """All scans of an E57 file, poses applied. ``max_bytes``: refuse a file whose scans declare
    more points than fit in this many decoded bytes, before any scan is read (E57's binary
    sections are bit-packed: a small file can declare billions of points).
    """
    check_xml(extract_xml(source.buffer))
    import pye57

    temporary = None
    path = source.path
    if path is None:
        handle, name = tempfile.mkstemp(suffix=".e57")
        with os.fdopen(handle, "wb") as f:
            f.write(bytes(source.buffer))
        path = temporary = Path(name)
    try:
        return _read(pye57, path, max_points=max_points, units=units, seed=seed, max_bytes=max_bytes)
    finally:
        if temporary is not None:
            temporary.unlink(missing_ok=True)


def _read(pye57, path: Path, *, max_points, units, seed, max_bytes=None) -> PointCloud:
    builder = CloudBuilder(max_points=max_points, seed=seed)
    grid = NoReturnCollector("spherical")
    positions = []
    try:
        with pye57.E57(str(path)) as e57:
            scans = e57.scan_count
            if scans == 0:
                raise InvalidInput("E57: the file holds no scans", code="no_points")
            declared = sum(int(e57.get_header(i).point_count) for i in range(scans))
            check_size(declared * E57_DECODED_BYTES_PER_POINT, max_bytes, "decoded E57 data")
            for index in range(scans):
                header = e57.get_header(index)
                gridded = _readable_grid(header)
                data = e57.read_scan(
                    index,
                    intensity=True,
                    colors=True,
                    row_column=gridded,
                    ignore_missing_fields=True,
                    transform=True,
                )
                xyz = np.stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]], axis=1)
                if gridded:
                    try:
                        _collect_empty_cells(grid, index, header, data, xyz)
                    except (ValueError, TypeError, FloatingPointError, np.linalg.LinAlgError):
                        grid.refuse(index)
                colours = None
                if all(k in data for k in ("colorRed", "colorGreen", "colorBlue")):
                    colours = np.stack([data["colorRed"], data["colorGreen"], data["colorBlue"]], axis=1)
                    colours = _colour_to_u8(colours, e57, index)
                builder.add(
                    xyz,
                    colors=colours,
                    intensity=data.get("intensity"),
                    scan_index=np.full(len(xyz), index, dtype=np.int32),
                )
                positions.append(np.asarray(e57.scan_position(index), dtype=np.float64).reshape(3))
    except InvalidInput:
        raise
    except BaseException as exc:
        if isinstance(exc, KeyboardInterrupt | SystemExit | GeneratorExit | MemoryError):
            raise
        raise _bad(f"pye57 could not read the file ({type(exc).__name__}: {exc})") from exc
    return builder.build(
        source_format="e57",
        units=resolve_units("m", units),
        scanner_positions=np.array(positions),
        meta={"scans": len(positions), **grid.meta()},
        no_returns=grid.result(),
    )


#: pye57 reads row and column indices as 16-bit integers
MAX_GRID_INDEX = 65_535


def _readable_grid(header) -> bool:
    """The scan has row and column indices that pye57 can read (16-bit)."""
    if not {"rowIndex", "columnIndex"} <= set(header.point_fields):
        return False
    try:
        return max(int(header.rowMaximum), int(header.columnMaximum)) <= MAX_GRID_INDEX
    except Exception:  # no index bounds stored: the indices are read, and checked there
        return True


def _collect_empty_cells(grid: NoReturnCollector, index: int, header, data: dict, xyz: np.ndarray) -> None:
    """A gridded scan's cells that hold no valid point, within the valid points' own index range
    (the header's bounds are untrusted and may only narrow it), are its no-returns; the valid
    points fix the sweep, in the scan's own frame (the pose undone).
    """
    rows = np.asarray(data["rowIndex"], np.int32)
    cols = np.asarray(data["columnIndex"], np.int32)
    if len(rows) < 16:
        grid.refuse(index)
        return
    r0, r1, c0, c1 = int(rows.min()), int(rows.max()), int(cols.min()), int(cols.max())
    with contextlib.suppress(Exception):  # bounds stored: they may only narrow the range
        r0, r1 = max(r0, int(header.rowMinimum)), min(r1, int(header.rowMaximum))
        c0, c1 = max(c0, int(header.columnMinimum)), min(c1, int(header.columnMaximum))
    n_rows, n_cols = r1 - r0 + 1, c1 - c0 + 1
    if n_rows < 2 or n_cols < 2 or n_rows * n_cols > MAX_GRID_CELLS:
        grid.refuse(index)
        return
    grid.start_scan(n_rows, n_cols)
    row_stride, col_stride = grid.strides
    cells = np.stack([rows - r0, cols - c0], axis=1)
    del rows, cols
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < n_rows) & (cells[:, 1] >= 0) & (cells[:, 1] < n_cols)
    kept = np.flatnonzero(inside & grid.on_lattice(cells))
    present = np.zeros((-(-n_rows // row_stride), -(-n_cols // col_stride)), dtype=bool)
    present[cells[kept, 0] // row_stride, cells[kept, 1] // col_stride] = True
    rotation = np.asarray(header.rotation_matrix, np.float64) if header.has_pose() else np.eye(3)
    translation = np.asarray(header.translation, np.float64).reshape(3) if header.has_pose() else np.zeros(3)
    # global = R @ local + t, so local = (global - t) @ R; only the kept cells are turned back
    local = (np.asarray(xyz[kept], np.float64) - translation) @ rotation
    grid.add(cells[kept], local, np.ones(len(kept), bool))
    empty = np.argwhere(~present) * np.array([row_stride, col_stride])
    grid.add(empty, np.zeros((len(empty), 3)), np.zeros(len(empty), bool))
    # directions back into the common frame: d_global = R @ d_local = d_local @ R^T
    grid.end_scan(index, rotation.T)


def _colour_to_u8(colours: np.ndarray, e57, index: int) -> np.ndarray:
    """E57 colours are integers within the scan's colorLimits; scale them to 0..255."""
    try:
        limits = e57.get_header(index).node["colorLimits"]
        top = float(limits["colorRedMaximum"].value())
    except Exception:  # no limits stored: assume 8-bit
        top = 255.0
    if top <= 0:
        top = 255.0
    return np.clip(np.rint(np.asarray(colours, dtype=np.float64) * (255.0 / top)), 0, 255).astype(np.uint8)
