"""PLY writer with per-vertex attributes and the metadata as header comments.

Binary little-endian, written here (the header and two packed numpy records), so no copyleft
PLY library is a runtime dependency. Vertices stay in the mesh's own units (PLY has
no unit field) as float64 ``double`` so georeferenced coordinates keep their precision;
normals are float32. Every ``vertex_attributes`` entry of shape (V,) becomes a vertex
property of its own dtype (bool -> uchar, int64 -> int, float64 -> float), e.g.
``distance_to_scan`` and ``provenance``. Header comments: ``units <name>`` and
``c2r3d-metadata <one-line JSON>``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from models.export.metadata import one_line_json
from models.structures import Mesh

#: numpy kind -> PLY-compatible dtype for vertex attributes
_ATTRIBUTE_DTYPES: dict[str, str] = {"b": "u1", "u": "u4", "i": "i4", "f": "f4"}
METADATA_COMMENT = "c2r3d-metadata "
#: numpy little-endian dtype -> PLY property type
_PLY_TYPES: dict[str, str] = {
    "<f8": "double",
    "<f4": "float",
    "|u1": "uchar",
    "|i1": "char",
    "<u2": "ushort",
    "<i2": "short",
    "<u4": "uint",
    "<i4": "int",
}


def _attribute_dtype(values: np.ndarray) -> str:
    if values.dtype in (np.uint8, np.int8, np.uint16, np.int16, np.float32):
        return np.dtype(values.dtype).newbyteorder("<").str
    return np.dtype(_ATTRIBUTE_DTYPES.get(values.dtype.kind, "f4")).newbyteorder("<").str


def write_ply(mesh: Mesh, path: Path, metadata: dict, *, lower_levels=()) -> None:
    """Write ``mesh`` to a binary PLY at ``path`` (``lower_levels`` is ignored: one mesh per file)."""
    n = len(mesh.vertices)
    fields: list[tuple[str, str]] = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if mesh.vertex_normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    extra = {
        name: np.asarray(values)
        for name, values in sorted(mesh.vertex_attributes.items())
        if np.asarray(values).shape == (n,)
    }
    fields += [(name, _attribute_dtype(values)) for name, values in extra.items()]
    vertex = np.empty(n, dtype=fields)
    vertex["x"], vertex["y"], vertex["z"] = np.asarray(mesh.vertices, dtype=np.float64).T
    if mesh.vertex_normals is not None:
        vertex["nx"], vertex["ny"], vertex["nz"] = np.asarray(mesh.vertex_normals, dtype=np.float32).T
    for name, values in extra.items():
        vertex[name] = values
    face = np.empty(len(mesh.faces), dtype=[("count", "u1"), ("vertex_indices", "<i4", (3,))])
    face["count"] = 3
    face["vertex_indices"] = np.asarray(mesh.faces, dtype=np.int32)
    comments = [f"units {mesh.units}", METADATA_COMMENT + one_line_json(metadata)]
    header = ["ply", "format binary_little_endian 1.0"]
    header += [f"comment {c}" for c in comments]
    header.append(f"element vertex {n}")
    header += [f"property {_PLY_TYPES[np.dtype(t).str]} {name}" for name, t in fields]
    header += [f"element face {len(face)}", "property list uchar int vertex_indices", "end_header"]
    with open(path, "wb") as out:
        out.write(("\n".join(header) + "\n").encode("ascii"))
        out.write(vertex.tobytes())
        out.write(face.tobytes())
