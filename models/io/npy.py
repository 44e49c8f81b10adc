"""NumPy NPY / NPZ clouds (never unpickled: ``allow_pickle=False``).

NPY: an ``(N, 3+)`` float array (columns as for an unnamed XYZ table: 3 xyz, 6 xyz + normals or
colours, ...), or a structured array with x/y/z (nx/ny/nz, red/green/blue, intensity) fields.
NPZ: the keys ``write_cloud_npz`` writes (``points``, ``normals``, ``colors``, ``intensity``,
``offset``, ``scanner_positions``, ``scan_index``, ``units``), or any one (N, 3+) array when
``points`` is missing (``xyz``, ``pos``, ``arr_0``...).
"""

from __future__ import annotations

import io
import zipfile

import numpy as np

from models.errors import InvalidInput
from models.io.builder import CloudBuilder, normalise_unit, resolve_units
from models.io.source import Source, check_size
from models.io.text import _layout_by_count
from models.structures import PointCloud

_CHUNK = 2_000_000


def _load_error(exc: Exception, what: str) -> InvalidInput:
    text = str(exc)
    if "allow_pickle" in text or "Object arrays" in text:
        return InvalidInput(f"{what}: object arrays need unpickling, which is refused", code="unsafe_file")
    if (
        isinstance(exc, EOFError)
        or "truncat" in text.lower()
        or "cannot reshape" in text
        or "read" in text.lower()
    ):
        return InvalidInput(f"{what}: the file ends early ({text})", code="truncated_file")
    return InvalidInput(f"{what}: cannot parse ({type(exc).__name__}: {text})", code="corrupt_file")


def _feed_table(builder: CloudBuilder, array: np.ndarray) -> list[int]:
    if array.dtype.names:
        names = set(array.dtype.names)
        if not {"x", "y", "z"} <= names:
            raise InvalidInput("NPY: structured array without x, y, z fields", code="corrupt_file")
        from models.io.builder import add_structured
        from models.io.ply import COLOR_NAMES, INTENSITY_NAMES, NORMAL_NAMES, _first

        add_structured(
            builder,
            array,
            xyz=("x", "y", "z"),
            normals=_first(NORMAL_NAMES, names),
            colors=_first(COLOR_NAMES, names),
            intensity=next((n for n in INTENSITY_NAMES if n in names), None),
        )
        return []
    if array.ndim != 2 or array.shape[1] < 3 or array.dtype.kind not in "fiu":
        raise InvalidInput(f"NPY: expected an (N, 3+) numeric array, got {array.shape} {array.dtype}",
                           code="corrupt_file")  # fmt: skip
    layout = None
    for start in range(0, len(array), _CHUNK):
        values = np.asarray(array[start : start + _CHUNK], dtype=np.float64)
        if layout is None:
            layout = _layout_by_count(values)
        builder.add(
            values[:, list(layout["xyz"])],
            normals=values[:, list(layout["normals"])] if "normals" in layout else None,
            colors=values[:, list(layout["colors"])] if "colors" in layout else None,
            intensity=values[:, layout["intensity"]] if "intensity" in layout else None,
        )
    return list(layout.get("ignored", [])) if layout else []


def read_npy(source: Source, *, max_points=None, units=None, seed=0) -> PointCloud:
    """An ``.npy`` cloud: an (N, 3+) numeric array (columns as in an unnamed XYZ table) or a
    structured array with x/y/z fields; a file is memory-mapped, never unpickled.
    """
    try:
        if source.path is not None:
            array = np.load(source.path, mmap_mode="r", allow_pickle=False)
        else:
            array = np.load(io.BytesIO(bytes(source.buffer)), allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise _load_error(exc, "NPY") from exc
    if array.size == 0:
        raise InvalidInput("NPY: empty array", code="no_points")
    builder = CloudBuilder(max_points=max_points, seed=seed)
    ignored = _feed_table(builder, array)
    del array
    return builder.build(source_format="npy", units=resolve_units(None, units),
                         meta={"ignored_columns": ignored} if ignored else {})  # fmt: skip


def read_npz(source: Source, *, max_points=None, units=None, seed=0, max_bytes=None) -> PointCloud:
    """An ``.npz`` cloud: the keys ``write_cloud_npz`` writes, or the first (N, 3+) array when there
    is no ``points``; the archive's declared sizes are checked against ``max_bytes`` before anything
    is inflated.
    """
    stream = io.BytesIO(bytes(source.buffer)) if source.path is None else open(source.path, "rb")  # noqa: SIM115
    try:
        try:
            with zipfile.ZipFile(stream) as archive:
                members = archive.infolist()
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            raise InvalidInput(f"NPZ: not a readable archive ({exc})", code="corrupt_file") from exc
        # a zip bomb is rejected on the sizes the directory declares, before inflating anything
        total = sum(m.file_size for m in members)
        check_size(total, max_bytes, "decompressed NPZ data")
        stream.seek(0)
        try:
            arrays = np.load(stream, allow_pickle=False)
            keys = list(arrays.keys())
            if not keys:
                raise InvalidInput("NPZ: the archive holds no arrays", code="no_points")
            key = (
                "points"
                if "points" in keys
                else next((k for k in keys if arrays[k].ndim == 2 and arrays[k].shape[-1] >= 3), None)
            )
            if key is None:
                raise InvalidInput(f"NPZ: no (N, 3) array among {keys}", code="no_points")
            points = arrays[key]
            extras = {k: arrays[k] for k in keys if k != key}
        except InvalidInput:
            raise
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
            raise _load_error(exc, "NPZ") from exc
    finally:
        stream.close()
    if points.size == 0:
        raise InvalidInput("NPZ: empty points array", code="no_points")
    file_units = None
    if "units" in extras and extras["units"].shape == ():
        file_units = normalise_unit(str(extras["units"]))
    offset = extras.get("offset")
    builder = CloudBuilder(
        max_points=max_points, seed=seed, offset=np.zeros(3) if offset is not None else None
    )
    if key == "points" and points.ndim == 2 and points.shape[1] == 3:
        n = len(points)

        def attr(name, shape):
            value = extras.get(name)
            return value if value is not None and value.shape == shape else None

        builder.add(
            points,
            normals=attr("normals", (n, 3)),
            colors=attr("colors", (n, 3)),
            intensity=attr("intensity", (n,)),
            scan_index=attr("scan_index", (n,)),
        )
    else:
        _feed_table(builder, points)
    scanners = extras.get("scanner_positions")
    if scanners is not None and (scanners.ndim != 2 or scanners.shape[1] != 3):
        scanners = None
    cloud = builder.build(source_format="npz", units=resolve_units(file_units, units), scanner_positions=scanners,
                          meta={"keys": [key, *extras]})  # fmt: skip
    if offset is not None and offset.shape == (3,):
        from dataclasses import replace

        cloud = replace(cloud, offset=np.asarray(offset, dtype=np.float64))
    return cloud


def write_cloud_npz(cloud: PointCloud, stream) -> None:
    """Compressed NPZ with one key per ``PointCloud`` field (``meta`` is not stored)."""
    arrays = {"points": cloud.points, "offset": cloud.offset, "units": np.array(cloud.units)}
    for name in ("normals", "colors", "intensity", "scanner_positions", "scan_index"):
        value = getattr(cloud, name)
        if value is not None:
            arrays[name] = value
    np.savez_compressed(stream, **arrays)  # type: ignore[arg-type]  # numpy stub: **kwds could fill allow_pickle
