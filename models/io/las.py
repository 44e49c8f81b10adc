"""LAS and LAZ via laspy (+ lazrs for LAZ).

LAS (uncompressed): laspy parses the header and VLRs; the point records are then viewed in place
on the memory map with laspy's own record dtype, and scaled in chunks (``X * scale + offset`` in
float64, minus the recentring offset, then float32), so a 10-million-point file needs no full
float64 copy. LAZ: laspy's chunk iterator decompresses ``LAZ_CHUNK`` points at a time.

Georeferenced coordinates: when the header bounding box lies beyond ``RECENTRE_ABOVE`` units
from the origin, the rounded box centre becomes ``PointCloud.offset`` (float64).

Units come from the CRS: GeoTIFF ``ProjLinearUnitsGeoKey`` (3076: 9001 metre, 9002 foot,
9003 US survey foot) or the unit of a WKT VLR; metres otherwise.

lazrs raises ``pyo3_runtime.PanicException``, which derives from BaseException, on corrupt
data (laspy#328): it is caught here and turned into ``corrupt_file``.
"""

from __future__ import annotations

import io
import re
import struct

import numpy as np

from models.errors import InvalidInput
from models.io.builder import RECENTRE_ABOVE, CloudBuilder, resolve_units
from models.io.source import Source, check_size
from models.structures import PointCloud

LAZ_CHUNK = 1_000_000
_EPSG_UNITS = {9001: "m", 9002: "ft", 9003: "us-ft", 9036: "km"}


def _crash(exc: BaseException) -> InvalidInput:
    return InvalidInput(f"LAS/LAZ: cannot decode ({type(exc).__name__}: {exc})", code="corrupt_file")


def _is_fatal(exc: BaseException) -> bool:
    return isinstance(exc, KeyboardInterrupt | SystemExit | GeneratorExit | MemoryError)


def las_units(header) -> str | None:
    """Linear unit from GeoKeys or WKT, as a ``METRES_PER_UNIT`` key; None when unstated."""
    for vlr in list(header.vlrs) + list(getattr(header, "evlrs", None) or []):
        for key in getattr(vlr, "geo_keys", None) or []:
            if key.id == 3076 and key.value_offset in _EPSG_UNITS:
                return _EPSG_UNITS[key.value_offset]
    for vlr in list(header.vlrs) + list(getattr(header, "evlrs", None) or []):
        wkt = getattr(vlr, "string", None)
        if isinstance(wkt, bytes):
            wkt = wkt.decode("latin-1", "replace")
        if not isinstance(wkt, str) or "UNIT" not in wkt:
            continue
        # the projected CRS's own unit is the last top-level UNIT before any VERT_CS
        horizontal = wkt.split("VERT_CS")[0]
        units = re.findall(r'UNIT\["([^"]+)"', horizontal)
        if not units:
            continue
        name = units[-1].lower()
        if "survey" in name or "us" in name.split("_"):
            return "us-ft"
        if "foot" in name or "feet" in name:
            return "ft"
        if "metre" in name or "meter" in name:
            return "m"
    return None


def _offset_for(header) -> np.ndarray:
    mins, maxs = np.asarray(header.mins, dtype=np.float64), np.asarray(header.maxs, dtype=np.float64)
    if not (np.isfinite(mins).all() and np.isfinite(maxs).all()):
        return np.zeros(3)
    if max(np.abs(mins).max(), np.abs(maxs).max()) > RECENTRE_ABOVE:
        return np.round((mins + maxs) / 2.0)
    return np.zeros(3)


def precheck_header(buffer) -> None:
    """Validate the public header block before laspy sees it.

    laspy trusts the header's VLR count and loops over it (0xFFFFFFFF VLRs spin for minutes on a
    40-byte file), so the counts and offsets are checked against the file size here first.
    """
    size = len(buffer)
    if size < 227:
        raise InvalidInput("LAS: the file ends inside the 227-byte header", code="truncated_file")
    head = bytes(buffer[:375])
    header_size, point_offset, n_vlrs = struct.unpack_from("<HII", head, 94)
    minor = head[25]
    if header_size < 227 or point_offset < header_size:
        raise InvalidInput("LAS: header size / point offset are inconsistent", code="corrupt_file")
    if point_offset > size:
        raise InvalidInput("LAS: the point data starts past the end of the file", code="truncated_file")
    if n_vlrs * 54 > point_offset - header_size:
        raise InvalidInput(f"LAS: {n_vlrs} VLRs cannot fit before the point data", code="header_mismatch")
    if minor >= 4 and size >= 375 and header_size >= 375:
        start_evlr, n_evlrs = struct.unpack_from("<QI", head, 235)
        if n_evlrs and (start_evlr > size or n_evlrs * 60 > size - start_evlr):
            raise InvalidInput(f"LAS: {n_evlrs} EVLRs cannot fit in the file", code="header_mismatch")


def check_chunk_table_header(source: Source, header) -> None:
    """Check the LAZ chunk table's chunk count against the file size before lazrs reads it.

    lazrs allocates the table at the count it finds and aborts the whole process (a Rust
    allocation failure, not an exception) when that fails (found by fuzzing: a corrupt count
    asked for 34 GB). The table's offset is the int64 at the start of the point data, or, when
    that is -1 (a streaming writer), the file's last 8 bytes, as LASzip reads it.
    """
    buffer, start = source.buffer, int(header.offset_to_point_data)
    if start + 8 > len(buffer):
        raise InvalidInput("LAZ: the file ends before the chunk table offset", code="truncated_file")
    (table,) = struct.unpack_from("<q", buffer, start)
    if table == -1 and len(buffer) >= start + 16:
        (table,) = struct.unpack_from("<q", buffer, len(buffer) - 8)
    if not start + 8 <= table <= len(buffer) - 8:
        raise InvalidInput(f"LAZ: the chunk table offset {table} is outside the file", code="corrupt_file")
    _version, chunks = struct.unpack_from("<II", buffer, table)
    # every chunk holds at least its raw first point
    if chunks * int(header.point_format.size) > table - start:
        raise InvalidInput(f"LAZ: {chunks} chunks cannot fit before the chunk table", code="header_mismatch")


#: point format -> layers of a LASzip v3 (layered) chunk besides one per extra byte:
#: 9 for the core point14 fields, then RGB, NIR, wave packet
_LAYERS = {6: 9, 7: 10, 8: 11, 9: 10, 10: 12}


def check_layered_chunks(source: Source, header) -> None:
    """Check every LAZ 1.4 (point format 6-10) chunk's layer sizes against the chunk's size.

    lazrs allocates and zero-fills each layer at the size the chunk claims before it reads it,
    so one corrupt u32 costs up to 4 GiB and 10+ s before "failed to fill whole buffer" (found
    by fuzzing: a 33 kB COPC file took 13 s and 2.6 GB). A layered chunk is the raw first
    point, a u32 point count, one u32 size per layer, then the layers.
    """
    layers = _LAYERS.get(int(header.point_format.id))
    if layers is None:
        return
    import lazrs

    layers += int(header.point_format.num_extra_bytes)
    laszip = next((v for v in header.vlrs if getattr(v, "record_id", None) == 22204), None)
    if laszip is None:
        raise InvalidInput("LAZ: the LASzip VLR is missing", code="corrupt_file")
    stream = source.stream()
    start = int(header.offset_to_point_data)
    stream.seek(start)
    try:
        table = lazrs.read_chunk_table(stream, lazrs.LazVlr(laszip.record_data))
    except BaseException as exc:
        if _is_fatal(exc):
            raise
        raise _crash(exc) from exc
    buffer, raw = source.buffer, int(header.point_format.size)
    position = start + 8  # after the chunk table's offset
    for _, byte_count in table:
        fixed = raw + 4 + 4 * layers
        if byte_count < fixed or position + byte_count > len(buffer):
            raise InvalidInput("LAZ: a chunk runs past the end of the file", code="truncated_file")
        sizes = np.frombuffer(buffer, "<u4", layers, position + raw + 4)
        if int(sizes.sum(dtype=np.uint64)) > byte_count - fixed:
            raise InvalidInput("LAZ: a chunk's layer sizes exceed the chunk", code="corrupt_file")
        position += byte_count


def _integer_recentring(header, scales, offsets, recentre):
    """(centre (3,) int32, scales float32, residual float32) for the fast path, or (None, None, None).

    true - recentre = (raw - c) * scale + (offsets + c * scale - recentre). The int32 difference
    ``raw - c`` is exact; it is then small enough (< 2**24 steps from the header box, checked) for
    float32 to hold exactly, so the float32 result is as precise as the float64 route.
    """
    mins, maxs = np.asarray(header.mins, np.float64), np.asarray(header.maxs, np.float64)
    if not (np.isfinite(mins).all() and np.isfinite(maxs).all()) or np.any(scales <= 0):
        return None, None, None
    centre = np.round((recentre - offsets) / scales)
    lo, hi = (mins - offsets) / scales - centre, (maxs - offsets) / scales - centre
    if np.abs(np.concatenate([lo, hi])).max() >= 2**24 or np.abs(centre).max() >= 2**31:
        return None, None, None
    residual = offsets + centre * scales - recentre
    return centre.astype(np.int32), scales.astype(np.float32), residual.astype(np.float32)


def read_las(source: Source, *, max_points=None, units=None, seed=0, max_bytes=None) -> PointCloud:
    """LAS or LAZ (decided by the header's compression bit). ``max_bytes``: refuse a LAZ whose
    header declares more decompressed point records than this, before decoding any.
    """
    import laspy

    precheck_header(source.buffer)

    try:
        stream = source.stream()
        reader = laspy.open(stream, closefd=True)
    except BaseException as exc:
        if _is_fatal(exc):
            raise
        raise _las_open_error(exc, source) from exc
    with reader:
        header = reader.header
        count = int(header.point_count)
        record = header.point_format.size
        if count == 0:
            raise InvalidInput("LAS: the header says 0 points", code="no_points")
        scales = np.asarray(header.scales, dtype=np.float64)
        offsets = np.asarray(header.offsets, dtype=np.float64)
        recentre = _offset_for(header)

        shift = offsets - recentre
        integer_centre, scales32, residual32 = _integer_recentring(header, scales, offsets, recentre)

        builder = CloudBuilder(max_points=max_points, seed=seed, offset=recentre)
        names = set(header.point_format.dimension_names)
        colours = ("red", "green", "blue") if {"red", "green", "blue"} <= names else None

        def add(rows: np.ndarray) -> None:
            # per 256k-row slice: X * scale + (offset - recentre) in float64 temporaries that stay
            # in cache, stored straight into float32 (the builder gets local coordinates)
            scratch = np.empty((262_144, 3), dtype=np.float64)
            for begin in range(0, len(rows), 262_144):
                part = rows[begin : begin + 262_144]
                # X, Y, Z are the first three int32 of every record: one strided (n, 3) view
                raw = np.ndarray((len(part), 3), dtype="<i4", buffer=part, strides=(part.dtype.itemsize, 4))
                if integer_centre is not None:
                    # exact integer recentring, then float32 scaling of small integers
                    local = np.subtract(raw, integer_centre, dtype=np.int32).astype(np.float32)
                    local *= scales32
                    local += residual32
                else:
                    tmp = scratch[: len(part)]
                    np.multiply(raw, scales, out=tmp)
                    tmp += shift
                    local = tmp.astype(np.float32)
                builder.add(
                    local,
                    colors=None if colours is None else np.stack([part[c] for c in colours], axis=1),
                    intensity=part["intensity"].astype(np.float32),
                    local=True,
                    known_finite=True,
                )

        compressed = bool(header.are_points_compressed)
        if not compressed:
            start = int(header.offset_to_point_data)
            available = source.size - start
            if count * record > available:
                raise InvalidInput(
                    f"LAS: header promises {count} points ({count * record} bytes), {available} bytes follow",
                    code="header_mismatch" if available % record == 0 else "truncated_file",
                )
            dtype = header.point_format.dtype()
            rows = np.frombuffer(source.buffer, dtype, count, start)
            add(rows)
            del rows
        else:
            check_size(count * record, max_bytes, "decompressed LAZ data")
            if count * 2 > source.size * 200:  # LAZ rarely beats 10:1; 400:1 is a lie
                raise InvalidInput(
                    f"LAZ: {count} points cannot be in {source.size} bytes", code="header_mismatch"
                )
            check_chunk_table_header(source, header)
            check_layered_chunks(source, header)
            try:
                for chunk in reader.chunk_iterator(LAZ_CHUNK):
                    add(chunk.array)
            except InvalidInput:
                raise
            except BaseException as exc:
                if _is_fatal(exc):
                    raise
                raise _crash(exc) from exc
            if builder.rows_read < count:
                raise InvalidInput(
                    f"LAZ: header promises {count} points, {builder.rows_read} decoded", code="truncated_file"
                )
        file_units = las_units(header)
        meta = {
            "las_version": str(header.version),
            "point_format": int(header.point_format.id),
            "compressed": compressed,
            "scales": scales.tolist(),
            "las_offsets": offsets.tolist(),
        }
    return builder.build(
        source_format="laz" if compressed else "las",
        units=resolve_units(file_units, units),
        meta=meta,
    )


def _las_open_error(exc: BaseException, source: Source) -> InvalidInput:
    text = str(exc).lower()
    if source.size < 227 or "unexpected end" in text or "not enough" in text or "buffer" in text:
        return InvalidInput(f"LAS: the file ends inside the header ({exc})", code="truncated_file")
    return _crash(exc)


def write_las(cloud: PointCloud, path_or_stream, *, scale: float = 0.001, compress: bool = False) -> None:
    """A LAS 1.2 point-format-2/3 file (xyz, intensity, rgb); used by tests and the benchmark."""
    import laspy

    fmt = 2 if cloud.colors is not None else 0
    header = laspy.LasHeader(point_format=fmt, version="1.2")
    true = cloud.points.astype(np.float64) + cloud.offset
    header.offsets = np.floor(true.min(axis=0)) if len(true) else np.zeros(3)
    header.scales = np.array([scale, scale, scale])
    las = laspy.LasData(header)
    las.x, las.y, las.z = true[:, 0], true[:, 1], true[:, 2]
    if cloud.intensity is not None:
        las.intensity = np.clip(cloud.intensity, 0, 65535).astype(np.uint16)
    if cloud.colors is not None:
        c = cloud.colors.astype(np.uint16) * 257
        las.red, las.green, las.blue = c[:, 0], c[:, 1], c[:, 2]
    if isinstance(path_or_stream, io.IOBase):
        las.write(path_or_stream, do_compress=compress)
    else:
        las.write(str(path_or_stream), do_compress=compress)
