"""GLB (binary glTF 2.0) writer with LOD nodes and ``extras`` metadata.

Written directly (json + numpy) rather than through trimesh because trimesh's exporter keeps
no LOD structure and no custom vertex attributes. The layout:

- node 0, ``scan_frame``, is the scene's only root: its matrix rotates the scan's up direction
  onto glTF's +Y (``models.export.frame``) and its ``extras.up`` holds the inverse, so viewers
  show the part upright while every vertex stays in the scan's frame;
- node 1, its child, carries LOD 0, so every viewer shows the full mesh;
- with LODs, the coarser meshes are nodes listed only in node 1's ``MSFT_lod`` extension
  (``extensionsUsed``, not ``Required``): viewers that know it (Babylon.js, Unity/Unreal
  importers) switch levels by ``MSFT_screencoverage``; the others ignore them;
- the metadata is stored once, in ``scenes[0].extras``: what trimesh reads into
  ``Scene.metadata``, three.js into the scene's ``userData`` and Blender into the scene's custom
  properties (``models.io.read_glb_metadata`` reads it, units included); each mesh's ``extras``
  says its level and face count;
- vertex attributes become application-specific attributes ``_NAME`` (float32 SCALAR, as the
  spec asks for 4-byte aligned elements), e.g. ``_DISTANCE_TO_SCAN``.

Positions are float32 in metres; a far-away mesh gets a float64 node translation (see
``models.export.units.float32_origin``).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from models.errors import InvalidInput
from models.export.frame import DEFAULT_FRAME, UpFrame
from models.export.units import float32_origin
from models.structures import Mesh

_FLOAT, _UINT32 = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
#: screen coverage at which each level is dropped for the next (MSFT_lod), by level count
_SCREEN_COVERAGE = (0.5, 0.2, 0.05, 0.01, 0.002)


class _Builder:
    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, type_: str, component: int, target: int, minmax: bool = False) -> int:
        data = np.ascontiguousarray(array).tobytes()
        while len(self.blob) % 4:
            self.blob.append(0)
        self.views.append(
            {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data), "target": target}
        )
        self.blob.extend(data)
        accessor = {
            "bufferView": len(self.views) - 1,
            "componentType": component,
            "count": int(len(array)),
            "type": type_,
        }
        if minmax:
            accessor["min"] = [float(x) for x in array.min(axis=0)]
            accessor["max"] = [float(x) for x in array.max(axis=0)]
        self.accessors.append(accessor)
        return len(self.accessors) - 1


def _primitive(builder: _Builder, mesh: Mesh, origin: np.ndarray) -> dict:
    positions = (np.asarray(mesh.vertices, dtype=np.float64) - origin).astype(np.float32)
    attributes = {"POSITION": builder.add(positions, "VEC3", _FLOAT, _ARRAY_BUFFER, minmax=True)}
    if mesh.vertex_normals is not None:
        attributes["NORMAL"] = builder.add(
            np.asarray(mesh.vertex_normals, dtype=np.float32), "VEC3", _FLOAT, _ARRAY_BUFFER
        )
    for name, values in sorted(mesh.vertex_attributes.items()):
        values = np.asarray(values)
        if values.shape == (len(mesh.vertices),):
            attributes["_" + name.upper()] = builder.add(
                values.astype(np.float32), "SCALAR", _FLOAT, _ARRAY_BUFFER
            )
    indices = builder.add(
        np.asarray(mesh.faces, dtype=np.uint32).reshape(-1), "SCALAR", _UINT32, _ELEMENT_ARRAY_BUFFER
    )
    return {"attributes": attributes, "indices": indices, "mode": 4, "material": 0}


#: one plain PBR material, so importers that expect one (and viewers' lighting) have it
DEFAULT_MATERIAL = {
    "name": "c2r3d_default",
    "pbrMetallicRoughness": {
        "baseColorFactor": [0.78, 0.78, 0.8, 1.0],
        "metallicFactor": 0.0,
        "roughnessFactor": 0.6,
    },
}


def asset_name(metadata: dict) -> str:
    """The name of the mesh's node: the metadata's ``name``, else its source file's stem, else "mesh"."""
    name = metadata.get("name") or Path(str(metadata.get("source") or "")).stem
    return str(name) if name else "mesh"


def generator() -> str:
    """``asset.generator``: c2r3d and its version."""
    from models.versions import c2r3d_version

    return f"c2r3d {c2r3d_version()}"


def root_node(frame: UpFrame, children: list[int]) -> dict:
    """The scene's one root: a rotation taking the scan's up direction to glTF's +Y (none when the
    scan is Y-up), over ``children`` in the scan's frame; its ``extras`` say how to undo it.
    """
    node: dict = {"name": "scan_frame", "children": children, "extras": {"up": frame.to_dict()}}
    if frame.axis != "+y":
        # glTF matrices are column-major
        node["matrix"] = [float(x) for x in frame.to_y_up.T.reshape(-1)]
    return node


def write_document(path: Path, gltf: dict, builder: _Builder) -> None:
    """Serialise ``gltf`` (with ``builder``'s accessors and views) as one GLB at ``path``."""
    gltf["accessors"], gltf["bufferViews"] = builder.accessors, builder.views
    while len(builder.blob) % 4:
        builder.blob.append(0)
    gltf["buffers"] = [{"byteLength": len(builder.blob)}]
    text = json.dumps(gltf, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + len(builder.blob)
    with open(path, "wb") as fh:
        fh.write(struct.pack("<4sII", b"glTF", 2, total))
        fh.write(struct.pack("<I4s", len(text), b"JSON"))
        fh.write(text)
        fh.write(struct.pack("<I4s", len(builder.blob), b"BIN\x00"))
        fh.write(bytes(builder.blob))


def write_glb(
    mesh: Mesh,
    path: Path,
    metadata: dict,
    *,
    lower_levels: Sequence[Mesh] = (),
    frame: UpFrame = DEFAULT_FRAME,
) -> None:
    """Write ``mesh`` (in metres, the scan's frame) and optional coarser ``lower_levels`` to one
    GLB at ``path``, under a root node that stands the scan's ``frame.up`` on glTF's +Y.
    """
    builder = _Builder()
    levels = [mesh, *lower_levels]
    origin = float32_origin(np.asarray(mesh.vertices, dtype=np.float64))
    meshes, nodes = [], [root_node(frame, [1])]
    for k, level in enumerate(levels):
        meshes.append(
            {
                "name": f"lod{k}",
                "primitives": [_primitive(builder, level, origin)],
                "extras": {"lod": k, "faces": int(len(level.faces)), "vertices": int(len(level.vertices))},
            }
        )
        name = asset_name(metadata)
        node: dict = {"name": name if k == 0 else f"{name}_lod{k}", "mesh": k}
        if np.any(origin != 0.0):
            node["translation"] = [float(x) for x in origin]
        nodes.append(node)
    gltf: dict = {
        "asset": {"version": "2.0", "generator": generator()},
        "scene": 0,
        "scenes": [{"name": "c2r3d", "nodes": [0], "extras": metadata}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": [DEFAULT_MATERIAL],
    }
    if lower_levels:
        nodes[1]["extensions"] = {"MSFT_lod": {"ids": list(range(2, len(levels) + 1))}}
        coverage = list(_SCREEN_COVERAGE[: len(levels) - 1]) + [0.0]
        nodes[1]["extras"] = {"MSFT_screencoverage": coverage}
        gltf["extensionsUsed"] = ["MSFT_lod"]
    write_document(path, gltf, builder)


def read_glb_json(path: Path) -> dict:
    """The JSON chunk of a GLB (for inspection and tests of the layout)."""
    data = Path(path).read_bytes()
    magic, version, _ = struct.unpack("<4sII", data[:12])
    if magic != b"glTF" or version != 2:
        raise InvalidInput(f"{path} is not a glTF 2.0 binary", code="unrecognised_format")
    length, kind = struct.unpack("<I4s", data[12:20])
    if kind != b"JSON":
        raise InvalidInput(f"{path}: first chunk is not JSON", code="corrupt_file")
    return json.loads(data[20 : 20 + length])
