"""OBJ and binary STL writers.

Both keep the mesh's own units (neither format has a unit field). OBJ carries the units and
the metadata as ``#`` comments and per-vertex normals (``f a//a``); STL has room only for an
80-byte header, which says ``c2r3d units=<name>`` and the LOD level; the rest of the metadata
cannot travel in an STL.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from models.export.metadata import one_line_json
from models.structures import Mesh

OBJ_METADATA_COMMENT = "# c2r3d-metadata "


def write_obj(mesh: Mesh, path: Path, metadata: dict, *, lower_levels=()) -> None:
    """Wavefront OBJ at ``path``: ``v``, optional ``vn`` and 1-based ``f`` lines."""
    buf = io.StringIO()
    buf.write("# written by c2r3d\n")
    buf.write(f"# units: {mesh.units}\n")
    buf.write(OBJ_METADATA_COMMENT + one_line_json(metadata) + "\n")
    buf.write("o mesh\n")
    np.savetxt(buf, np.asarray(mesh.vertices, dtype=np.float64), fmt="v %.12g %.12g %.12g")
    faces = np.asarray(mesh.faces, dtype=np.int64) + 1
    if mesh.vertex_normals is not None:
        np.savetxt(buf, np.asarray(mesh.vertex_normals, dtype=np.float64), fmt="vn %.7g %.7g %.7g")
        np.savetxt(buf, np.repeat(faces, 2, axis=1), fmt="f %d//%d %d//%d %d//%d")
    else:
        np.savetxt(buf, faces, fmt="f %d %d %d")
    Path(path).write_text(buf.getvalue(), encoding="ascii")


def stl_header(mesh: Mesh, metadata: dict) -> bytes:
    """The 80-byte STL header: never starts with ``solid`` (readers would take it for ASCII)."""
    lod = metadata.get("lod", {}).get("level", 0) if isinstance(metadata.get("lod"), dict) else 0
    text = f"c2r3d units={mesh.units} lod={lod}".encode("ascii")[:80]
    return text.ljust(80, b" ")


def write_stl(mesh: Mesh, path: Path, metadata: dict, *, lower_levels=()) -> None:
    """Binary STL at ``path`` with float32 facet normals and vertices in the mesh's units."""
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, norm, out=np.zeros_like(normals), where=norm > 0)
    record = np.zeros(
        len(faces), dtype=[("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")]
    )
    record["normal"] = normals
    record["vertices"] = tri
    with open(path, "wb") as fh:
        fh.write(stl_header(mesh, metadata))
        fh.write(np.uint32(len(faces)).tobytes())
        fh.write(record.tobytes())
