"""Scanner and mesh file I/O: content-detected readers, writers, ``probe``.

Public API::

    detect_format(head, filename=None, size=None) -> str
    read_cloud(source, *, format=None, max_points=None, units=None, max_bytes=None, seed=0) -> PointCloud
    read_mesh(source, *, format=None, units=None, max_bytes=None) -> Mesh
    write_cloud(cloud, path, *, format=None) -> None          # ply, xyz, npz
    write_mesh(mesh, path, *, format=None, metadata=None)     # glb, ply, obj
    probe(source, *, format=None, max_bytes=None) -> CloudInfo
    read_glb_metadata(source) -> dict

Every failure a caller can cause raises ``InvalidInput`` with a stable ``code`` (see
``models.errors``); no other exception escapes a reader: ``read_cloud`` wraps anything
unexpected as ``corrupt_file``. Units are a label, never a conversion: points stay in the file's
own units, and ``units=`` overrides the label the file gives (metres when it gives none).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from models.errors import InvalidInput
from models.io.builder import check_max_points
from models.io.detect import CLOUD_FORMATS, EXTENSIONS, detect_format, extension_of
from models.io.e57 import read_e57
from models.io.las import read_las
from models.io.meshes import (
    read_glb_metadata as _glb_metadata,
)
from models.io.meshes import (
    read_mesh_trimesh,
    read_mesh_vertices,
    write_mesh_glb,
    write_mesh_obj,
)
from models.io.npy import read_npy, read_npz, write_cloud_npz
from models.io.pcd import read_pcd
from models.io.ply import read_ply_cloud, read_ply_mesh, write_cloud_ply, write_mesh_ply
from models.io.source import Source, SourceLike, open_source
from models.io.text import read_pts, read_ptx, read_xyz, write_cloud_xyz
from models.structures import Mesh, PointCloud

__all__ = [
    "CLOUD_FORMATS",
    "CLOUD_READERS",
    "CLOUD_WRITERS",
    "MESH_FORMATS",
    "MESH_READERS",
    "MESH_WRITERS",
    "CloudInfo",
    "detect_format",
    "probe",
    "read_cloud",
    "read_glb_metadata",
    "read_mesh",
    "write_cloud",
    "write_mesh",
]


def _mesh_vertices(fmt: str) -> Callable[..., PointCloud]:
    def reader(source: Source, **kwargs) -> PointCloud:
        return read_mesh_vertices(source, fmt, **kwargs)

    return reader


def _trimesh_mesh(fmt: str) -> Callable[..., Mesh]:
    def reader(source: Source, **kwargs) -> Mesh:
        return read_mesh_trimesh(source, fmt, **kwargs)

    return reader


#: format -> reader(source, *, max_points, units, seed) -> PointCloud
CLOUD_READERS: dict[str, Callable[..., PointCloud]] = {
    "ply": read_ply_cloud,
    "xyz": read_xyz,
    "pts": read_pts,
    "ptx": read_ptx,
    "pcd": read_pcd,
    "e57": read_e57,
    "las": read_las,
    "laz": read_las,
    "npy": read_npy,
    "npz": read_npz,
    "obj": _mesh_vertices("obj"),
    "stl": _mesh_vertices("stl"),
    "off": _mesh_vertices("off"),
    "glb": _mesh_vertices("glb"),
}
#: readers that also enforce ``max_bytes`` on decompressed sizes
_DECOMPRESSING = {"pcd", "npz", "las", "laz", "e57", "glb"}

MESH_FORMATS = ("ply", "obj", "stl", "off", "glb")
#: format -> reader(source, *, units) -> Mesh
MESH_READERS: dict[str, Callable[..., Mesh]] = {
    "ply": read_ply_mesh,
    "obj": _trimesh_mesh("obj"),
    "stl": _trimesh_mesh("stl"),
    "off": _trimesh_mesh("off"),
    "glb": _trimesh_mesh("glb"),
}

#: format -> writer(cloud, binary stream)
CLOUD_WRITERS: dict[str, Callable[[PointCloud, object], None]] = {
    "ply": write_cloud_ply,
    "xyz": write_cloud_xyz,
    "npz": write_cloud_npz,
}
#: format -> writer(mesh, binary stream, metadata)
MESH_WRITERS: dict[str, Callable[[Mesh, object, dict | None], None]] = {
    "glb": write_mesh_glb,
    "ply": lambda mesh, stream, metadata: write_mesh_ply(
        mesh, stream, [f"{k} {v}" for k, v in (metadata or {}).items() if "\n" not in f"{k} {v}"]
    ),
    "obj": lambda mesh, stream, metadata: write_mesh_obj(mesh, stream),
}


def _resolve_format(source: Source, format: str | None, valid) -> str:
    if format is not None:
        fmt = format.lower().lstrip(".")
        fmt = EXTENSIONS.get(fmt, fmt)
        if fmt not in valid:
            raise InvalidInput(
                f"format {format!r} is not readable here; valid: {', '.join(valid)}",
                code="unsupported_format",
                details={"valid": list(valid)},
            )
        return fmt
    if source.size == 0:
        raise InvalidInput("the file is empty", code="no_points")
    fmt = detect_format(source.head, source.name, source.size)
    if fmt not in valid:
        raise InvalidInput(
            f"{fmt} files hold no {'mesh' if valid is MESH_FORMATS else 'cloud'} this reader can use",
            code="unsupported_format",
        )
    return fmt


def _guarded(call: Callable, *args, **kwargs):
    """Run a reader; anything but InvalidInput becomes ``corrupt_file`` (no other error escapes)."""
    try:
        return call(*args, **kwargs)
    except InvalidInput:
        raise
    except MemoryError as exc:
        raise InvalidInput("the file needs more memory than is available", code="too_large") from exc
    except (RecursionError, Exception) as exc:
        raise InvalidInput(
            f"cannot read the file ({type(exc).__name__}: {exc})", code="corrupt_file"
        ) from exc


def read_cloud(
    source: SourceLike,
    *,
    format: str | None = None,
    max_points: int | None = None,
    units: str | None = None,
    max_bytes: int | None = None,
    seed: int = 0,
    max_decoded_bytes: int | None = None,
) -> PointCloud:
    """Read a point cloud from a path or bytes.

    format: force a reader (else detected from content); max_points: uniform random subsample
    of at most this many points, deterministic for ``seed``; units: override the unit label;
    max_bytes: refuse larger inputs (``too_large``); max_decoded_bytes: refuse compressed data
    (PCD binary_compressed, NPZ, LAZ, E57, a GLB's accessors) that would decode to more than this,
    before allocating it (default ``max_bytes``).
    Returns ``points: (N, 3) float32`` in the file's frame minus ``offset``; rows with
    non-finite coordinates are dropped and counted in ``meta["dropped_non_finite"]``.
    """
    check_max_points(max_points)
    with open_source(source, max_bytes) as opened:
        fmt = _resolve_format(opened, format, CLOUD_FORMATS)
        if units is None and fmt == "obj":
            units = _comment_units(opened)
        kwargs = {"max_points": max_points, "units": units, "seed": seed}
        if fmt in _DECOMPRESSING:
            kwargs["max_bytes"] = max_bytes if max_decoded_bytes is None else max_decoded_bytes
        cloud = _guarded(CLOUD_READERS[fmt], opened, **kwargs)
    return cloud


def _comment_units(opened: Source) -> str | None:
    """A ``# units mm`` comment near the top of a text mesh (what ``write_mesh_obj`` writes)."""
    from models.io.builder import normalise_unit

    for line in opened.head.decode("latin-1").splitlines()[:10]:
        words = line.lstrip("#").split()
        if line.startswith("#") and len(words) == 2 and words[0] == "units":
            return normalise_unit(words[1])
    return None


def read_mesh(
    source: SourceLike,
    *,
    format: str | None = None,
    units: str | None = None,
    max_bytes: int | None = None,
) -> Mesh:
    """Read a triangle mesh (PLY/OBJ/STL/OFF/GLB) from a path or bytes.

    Returns ``Mesh(vertices (V, 3) float64, faces (F, 3) int64)`` in the file's units.
    """
    with open_source(source, max_bytes) as opened:
        fmt = _resolve_format(opened, format, MESH_FORMATS)
        if units is None and fmt == "obj":
            units = _comment_units(opened)
        return _guarded(MESH_READERS[fmt], opened, units=units)


def recorded_mesh_units(source: SourceLike, *, format: str | None = None) -> str | None:
    """The unit a mesh file records itself (a GLB: its ``extras.units``, metres by the glTF
    spec; a PLY or OBJ: its ``units`` comment), or None for a file that records none (STL, OFF,
    a PLY or OBJ without the comment), whose unit ``read_mesh`` can only assume.
    """
    from models.io.builder import normalise_unit
    from models.io.meshes import read_glb_metadata
    from models.io.ply import parse_header

    with open_source(source, None) as opened:
        fmt = _resolve_format(opened, format, MESH_FORMATS)
        if fmt == "glb":
            return normalise_unit(str(read_glb_metadata(opened.buffer).get("units", "m"))) or "m"
        if fmt == "obj":
            return _comment_units(opened)
        if fmt == "ply":
            return parse_header(opened.buffer).units()
    return None


def _target_format(path, format: str | None, valid) -> str:
    fmt = (format or extension_of(str(path)) or "").lower().lstrip(".")
    if fmt not in valid:
        raise InvalidInput(
            f"cannot write {fmt or 'files without an extension'!r}; valid: {', '.join(valid)}",
            code="unsupported_format",
            details={"valid": list(valid)},
        )
    return fmt


def _write_atomically(path, write: Callable[[object], None]) -> None:
    """Write into ``path.tmp`` then rename, so a reader never sees half a file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as stream:
        write(stream)
    os.replace(tmp, path)


def write_cloud(cloud: PointCloud, path: str | os.PathLike, *, format: str | None = None) -> None:
    """Write a cloud as ``ply`` (binary), ``xyz`` (text) or ``npz``; format defaults to the extension."""
    fmt = _target_format(path, format, tuple(CLOUD_WRITERS))
    _write_atomically(path, lambda stream: CLOUD_WRITERS[fmt](cloud, stream))


def write_mesh(
    mesh: Mesh, path: str | os.PathLike, *, format: str | None = None, metadata: dict | None = None
) -> None:
    """Write a mesh as ``glb`` (metadata in glTF extras), ``ply`` (binary) or ``obj``."""
    fmt = _target_format(path, format, tuple(MESH_WRITERS))
    _write_atomically(path, lambda stream: MESH_WRITERS[fmt](mesh, stream, metadata))


def read_glb_metadata(source: SourceLike) -> dict:
    """The ``extras`` dict that ``write_mesh(..., metadata=...)`` stored in a GLB."""
    with open_source(source) as opened:
        return _glb_metadata(opened.buffer)


@dataclass(frozen=True)
class CloudInfo:
    """What ``c2r3d info`` prints about a scan."""

    format: str
    """reader name, e.g. ``"ply"``"""
    point_count: int
    """finite points the reader returns"""
    bbox_min: tuple[float, float, float]
    """(3,) lower corner in true file coordinates (offset added back), file units"""
    bbox_max: tuple[float, float, float]
    """(3,) upper corner, same frame"""
    units: str
    """unit label, a ``METRES_PER_UNIT`` key"""
    scans: int
    """number of scanner positions (0 when the file has no poses)"""
    extra: dict = field(default_factory=dict)
    """attributes present, dropped-row counts, header facts"""


def probe(source: SourceLike, *, format: str | None = None, max_bytes: int | None = None) -> CloudInfo:
    """Read a scan once and summarise it (header facts + one pass over the data)."""
    cloud = read_cloud(source, format=format, max_bytes=max_bytes)
    lo = cloud.points.min(axis=0).astype(np.float64) + cloud.offset
    hi = cloud.points.max(axis=0).astype(np.float64) + cloud.offset
    extra = {
        "normals": cloud.normals is not None,
        "colors": cloud.colors is not None,
        "intensity": cloud.intensity is not None,
        "offset": cloud.offset.tolist(),
        **{k: v for k, v in cloud.meta.items() if isinstance(v, int | float | str | bool | list | dict)},
    }
    return CloudInfo(
        format=cloud.source_format,
        point_count=len(cloud),
        bbox_min=(float(lo[0]), float(lo[1]), float(lo[2])),
        bbox_max=(float(hi[0]), float(hi[1]), float(hi[2])),
        units=cloud.units,
        scans=0 if cloud.scanner_positions is None else len(cloud.scanner_positions),
        extra=extra,
    )
