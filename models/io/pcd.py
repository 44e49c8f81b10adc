"""PCL's PCD: ascii, binary and binary_compressed, v0.7 and legacy v.5 headers.

Header keywords: VERSION, FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS, DATA.
Legacy (.5) files may omit COUNT (all 1), VIEWPOINT (identity) and POINTS (WIDTH x HEIGHT).
``binary`` stores rows (array of structs); ``binary_compressed`` stores two uint32 (compressed,
uncompressed size) then LZF data that decodes to one column per field (struct of arrays).
Organised clouds (HEIGHT > 1) keep their NaN "no return" pixels in the file; they are dropped and
counted like every non-finite row, and ``meta["organized"]`` keeps (width, height). With a
VIEWPOINT their directions are recovered as a camera's no-returns (``models.io.grid``).

Colour: a packed ``rgb`` (F 4) or ``rgba`` (U 4) field holds 0x00RRGGBB in its 32 bits.
Units: PCD has no unit field; PCL works in metres, so metres unless ``units=`` says otherwise.
The VIEWPOINT translation is the sensor origin (PCL orients normals towards it), so it becomes
the single scanner position.
"""

from __future__ import annotations

from typing import cast

import numpy as np

from models.errors import InvalidInput
from models.io.builder import CloudBuilder, add_structured, resolve_units
from models.io.grid import NoReturnCollector
from models.io.lzf import lzf_decompress
from models.io.source import Source, check_size
from models.io.text import TEXT_CHUNK_LINES, _parse_rows
from models.structures import PointCloud

_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8",
          ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8"}  # fmt: skip


def _bad(message: str, code: str = "corrupt_file") -> InvalidInput:
    return InvalidInput(f"PCD: {message}", code=code)


def parse_header(buffer) -> tuple[dict, int]:
    """(header fields, byte offset of the data)."""
    head = bytes(buffer[: 1 << 16])
    fields: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = head.find(b"\n", pos)
        if end < 0:
            raise _bad("the file ends inside the header (no DATA line)", "truncated_file")
        line = head[pos:end].decode("latin-1").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        fields[key.upper()] = values
        if key.upper() == "DATA":
            return fields, pos


def _layout(fields: dict) -> tuple[np.dtype, list[str], int, int, str]:
    names = fields.get("FIELDS") or fields.get("COLUMNS")
    if not names:
        raise _bad("no FIELDS line")
    n = len(names)
    try:
        sizes = [int(v) for v in fields.get("SIZE", ["4"] * n)]
        types = fields.get("TYPE", ["F"] * n)
        counts = [int(v) for v in fields.get("COUNT", ["1"] * n)]
        width = int(fields.get("WIDTH", ["0"])[0])
        height = int(fields.get("HEIGHT", ["1"])[0])
        points = int(fields["POINTS"][0]) if "POINTS" in fields else width * height
    except (ValueError, IndexError) as exc:
        raise _bad(f"bad number in the header ({exc})") from exc
    if not (len(sizes) == len(types) == len(counts) == n):
        raise _bad("FIELDS, SIZE, TYPE and COUNT have different lengths", "header_mismatch")
    if min(counts) < 0 or width < 0 or height < 0 or points < 0:
        raise _bad("negative counts in the header", "header_mismatch")
    if width * height != points and width * height != 0:
        raise _bad(f"WIDTH x HEIGHT = {width * height} but POINTS = {points}", "header_mismatch")
    dtype_fields = []
    for k, (name, size, kind, count) in enumerate(zip(names, sizes, types, counts)):
        code = _TYPES.get((kind.upper(), size))
        if code is None:
            raise _bad(f"field {name}: unsupported TYPE {kind} SIZE {size}")
        label = name if name != "_" else f"_pad{k}"
        dtype_fields.append((label, "<" + code, (count,)) if count != 1 else (label, "<" + code))
    mode = fields["DATA"][0].lower() if fields.get("DATA") else ""
    return np.dtype(dtype_fields), names, width, height, mode


def _viewpoint(fields: dict) -> np.ndarray | None:
    if "VIEWPOINT" not in fields:
        return None
    try:
        values = np.array(fields["VIEWPOINT"], dtype=np.float64)
    except ValueError:
        return None
    return values[:3][None] if len(values) >= 3 else None


def _field_names(dtype: np.dtype) -> tuple[str, ...]:
    """The field names of a structured row dtype (every PCD encoding is read into one)."""
    names = dtype.names
    assert names is not None  # the row dtypes here are always structured
    return names


def read_pcd(source: Source, *, max_points=None, units=None, seed=0, max_bytes=None) -> PointCloud:
    """Read a PCD file (any of the three data encodings)."""
    fields, data_start = parse_header(source.buffer)
    dtype, names, width, height, mode = _layout(fields)
    points = int(fields["POINTS"][0]) if "POINTS" in fields else width * height
    present = set(_field_names(dtype))
    if not {"x", "y", "z"} <= present:
        raise _bad("no x, y, z fields")
    if points == 0:
        raise InvalidInput("PCD: POINTS is 0", code="no_points")
    available = source.size - data_start
    if mode == "ascii":
        rows = _ascii_rows(source, data_start, dtype, points)
    elif mode == "binary":
        need = points * dtype.itemsize
        if need > available:
            whole = available % dtype.itemsize == 0
            raise _bad(
                f"header promises {points} points ({need} bytes) but {available} bytes follow",
                "header_mismatch" if whole else "truncated_file",
            )
        rows = np.frombuffer(source.buffer, dtype, points, data_start)
    elif mode == "binary_compressed":
        rows = _compressed_rows(source, data_start, dtype, points, max_bytes)
    else:
        raise _bad(f"unknown DATA mode {mode!r}", "unsupported_format")
    normals = (
        ("normal_x", "normal_y", "normal_z") if {"normal_x", "normal_y", "normal_z"} <= present else None
    )
    viewpoint = _viewpoint(fields)
    no_returns = _organised_no_returns(rows, width, height, viewpoint) if height > 1 else None
    builder = CloudBuilder(max_points=max_points, seed=seed)
    colour_field = next((n for n in ("rgb", "rgba") if n in present and dtype[n].shape == ()), None)
    if colour_field:
        rows = _unpack_colour(rows, colour_field)
    intensity = next((n for n in ("intensity", "I") if n in present and dtype[n].shape == ()), None)
    add_structured(
        builder,
        rows,
        xyz=("x", "y", "z"),
        normals=normals,
        colors=("_r", "_g", "_b") if colour_field else None,
        intensity=intensity,
    )
    del rows
    meta = {"pcd_data": mode, "fields": names, "version": (fields.get("VERSION") or ["?"])[0]}
    if height > 1:
        meta["organized"] = [width, height]
    if no_returns is not None:
        meta.update(no_returns.meta())
    cloud = builder.build(
        source_format="pcd",
        units=resolve_units(None, units),
        scanner_positions=viewpoint,
        meta=meta,
        no_returns=None if no_returns is None else no_returns.result(),
    )
    if viewpoint is not None and cloud.scan_index is None:
        from dataclasses import replace

        cloud = replace(cloud, scan_index=np.zeros(len(cloud), dtype=np.int32))
    return cloud


def _organised_no_returns(rows: np.ndarray, width: int, height: int, viewpoint) -> NoReturnCollector | None:
    """The ``NaN`` pixels of an organised cloud as a camera's no-return directions (row-major
    pixels; the camera at the viewpoint), or None without a viewpoint.
    """
    if viewpoint is None or len(rows) != width * height:
        return None
    collector = NoReturnCollector("pinhole")
    try:
        collector.start_scan(height, width)
        row_stride, col_stride = collector.strides
        lattice = (
            np.arange(0, height, row_stride)[:, None] * width + np.arange(0, width, col_stride)[None, :]
        ).ravel()
        xyz = np.stack([rows[name][lattice] for name in ("x", "y", "z")], axis=1).astype(np.float64)
        hit = cast(np.ndarray, np.isfinite(xyz).all(axis=1))  # (n,) bool; numpy's stub adds np.bool
        cells = np.stack([lattice // width, lattice % width], axis=1)
        origin = np.asarray(viewpoint, np.float64).reshape(1, 3)
        collector.add(cells, np.where(hit[:, None], xyz - origin, 0.0), hit)
        collector.end_scan(0)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError):
        collector.refuse(0)
    return collector


def _ascii_rows(source: Source, start: int, dtype: np.dtype, points: int) -> np.ndarray:
    text = bytes(source.buffer[start:]).decode("latin-1")
    lines = [ln for ln in text.splitlines(keepends=True) if ln.strip()]
    if len(lines) < points:
        raise _bad(
            f"header promises {points} points, the file has {len(lines)} rows",
            "header_mismatch" if text.endswith("\n") else "truncated_file",
        )
    if len(lines) > points:
        raise _bad(f"header promises {points} points, the file has {len(lines)} rows", "header_mismatch")
    ncols = sum(int(np.prod(dtype[n].shape or (1,))) for n in _field_names(dtype))
    out = np.empty(points, dtype=dtype.newbyteorder("="))
    for begin in range(0, points, TEXT_CHUNK_LINES):
        chunk = lines[begin : begin + TEXT_CHUNK_LINES]
        values = _parse_rows(chunk, None, False, ncols, begin + TEXT_CHUNK_LINES >= points)
        col = 0
        block = out[begin : begin + len(chunk)]
        for name in _field_names(dtype):
            width = int(np.prod(dtype[name].shape or (1,)))
            part = values[:, col : col + width]
            if dtype[name].kind in "ui" and name in ("rgb", "rgba"):
                block[name] = part[:, 0].astype(np.uint32)
            elif dtype[name].kind == "f" and name in ("rgb", "rgba"):
                # ascii rgb is the float whose bits are the packed colour (PCL writes it so)
                block[name] = part[:, 0].astype(np.float32)
            else:
                block[name] = part.reshape(block[name].shape)
            col += width
    return out


def _compressed_rows(source: Source, start: int, dtype: np.dtype, points: int, max_bytes) -> np.ndarray:
    if source.size < start + 8:
        raise _bad("the file ends before the compressed block sizes", "truncated_file")
    compressed, uncompressed = (int(v) for v in np.frombuffer(source.buffer, "<u4", 2, start))
    if uncompressed != points * dtype.itemsize:
        raise _bad(
            f"compressed block decodes to {uncompressed} bytes, {points} points need {points * dtype.itemsize}",
            "header_mismatch",
        )
    if compressed > source.size - start - 8:
        raise _bad("the compressed block runs past the end of the file", "truncated_file")
    # LZF cannot expand more than ~(264/2)x; anything beyond is a lie, not data
    if uncompressed > 140 * max(compressed, 1):
        raise _bad("implausible compression ratio", "corrupt_file")
    check_size(uncompressed, max_bytes, "decompressed PCD data")
    raw = lzf_decompress(bytes(source.buffer[start + 8 : start + 8 + compressed]), uncompressed)
    out = np.empty(points, dtype=dtype)
    pos = 0
    for name in _field_names(dtype):
        field_dtype = dtype[name]
        nbytes = field_dtype.itemsize * points
        column = np.frombuffer(raw, field_dtype.base, points * int(np.prod(field_dtype.shape or (1,))), pos)
        out[name] = column.reshape(out[name].shape)
        pos += nbytes
    return out


def _unpack_colour(rows: np.ndarray, name: str) -> np.ndarray:
    """Add _r/_g/_b uint8 fields from a packed rgb/rgba field."""
    packed = np.ascontiguousarray(rows[name]).view(np.uint32) if rows.dtype[name].itemsize == 4 else None
    if packed is None:
        raise _bad(f"field {name} must be 4 bytes")
    extra = np.empty(len(rows), dtype=rows.dtype.descr + [("_r", "u1"), ("_g", "u1"), ("_b", "u1")])
    for n in _field_names(rows.dtype):
        extra[n] = rows[n]
    extra["_r"] = (packed >> 16) & 0xFF
    extra["_g"] = (packed >> 8) & 0xFF
    extra["_b"] = packed & 0xFF
    return extra


def write_pcd(cloud: PointCloud, stream, mode: str = "binary") -> None:
    """PCD v0.7 writer (``ascii`` or ``binary``) — used by the tests and handy for PCL users."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if cloud.normals is not None:
        fields += [("normal_x", "<f4"), ("normal_y", "<f4"), ("normal_z", "<f4")]
    if cloud.colors is not None:
        fields += [("rgb", "<u4")]
    rows = np.empty(len(cloud), dtype=fields)
    for j, n in enumerate("xyz"):
        rows[n] = cloud.points[:, j]
    if cloud.normals is not None:
        for j, n in enumerate(("normal_x", "normal_y", "normal_z")):
            rows[n] = cloud.normals[:, j]
    if cloud.colors is not None:
        c = cloud.colors.astype(np.uint32)
        rows["rgb"] = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    header = pcd_header(rows.dtype, len(rows), mode)
    stream.write(header)
    if mode == "binary":
        stream.write(rows.tobytes())
    else:
        for row in rows:
            stream.write((" ".join(repr(v.item()) for v in row) + "\n").encode())


def pcd_header(dtype: np.dtype, points: int, mode: str, height: int = 1) -> bytes:
    """The ASCII header of a PCD v0.7 file for structured rows of ``dtype`` (one count per field, a
    ``points // height`` by ``height`` organisation, identity viewpoint).
    """
    names = list(_field_names(dtype))
    sizes = [str(dtype[n].itemsize) for n in names]
    types = [{"f": "F", "u": "U", "i": "I"}[dtype[n].kind] for n in names]
    width = points // height
    text = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {' '.join(names)}\nSIZE {' '.join(sizes)}\nTYPE {' '.join(types)}\n"
        f"COUNT {' '.join('1' for _ in names)}\nWIDTH {width}\nHEIGHT {height}\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {mode}\n"
    )
    return text.encode("ascii")
