"""Artifacts of a scene reconstruction: one folder per object and one scene GLB.

Layout (names relative to the output folder, as the service stores them):

- ``objects/NN/mesh.<ext>`` (and ``mesh_lod<k>.<ext>``): each object through
  ``models.export.export`` with the caller's ``ExportOptions``, NN = the object's index (00 = the
  largest), the object's record (name, bbox, point count) in the file's metadata;
- ``scene.glb``: every object as its own named node (``object_00``, ...) in one glTF scene, in
  metres and in the scan's frame (a far-away scene gets one float64 origin on every node, as
  ``models.export.gltf`` does for single meshes). It carries the objects at full resolution
  (the per-object files carry the decimated levels).
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np

from models.errors import InvalidInput
from models.export import ExportOptions, ExportResult, export, json_safe
from models.export.gltf import _Builder, _primitive
from models.export.metadata import GENERATOR
from models.export.units import float32_origin, scale_to_metres
from models.structures import Mesh


def write_scene_glb(objects: list[tuple[str, Mesh]], path: Path, metadata: dict) -> None:
    """One GLB at ``path`` with a named node per (name, mesh); meshes in any known units (scaled
    to metres here), all in one frame."""
    if not objects:
        raise InvalidInput("a scene needs at least one object", code="empty_mesh")
    metres = [(name, scale_to_metres(mesh)[0]) for name, mesh in objects]
    origin = float32_origin(np.concatenate([np.asarray(m.vertices, dtype=np.float64) for _, m in metres]))
    builder = _Builder()
    meshes, nodes = [], []
    for k, (name, mesh) in enumerate(metres):
        meshes.append(
            {
                "name": name,
                "primitives": [_primitive(builder, mesh, origin)],
                "extras": {"faces": int(len(mesh.faces)), "vertices": int(len(mesh.vertices))},
            }
        )
        node: dict = {"name": name, "mesh": k}
        if np.any(origin != 0.0):
            node["translation"] = [float(x) for x in origin]
        nodes.append(node)
    meta = json_safe({"generator": GENERATOR, **metadata, "units": "m", "frame": "scan"})
    gltf = {
        "asset": {"version": "2.0", "generator": "c2r3d", "extras": meta},
        "extras": meta,
        "scene": 0,
        "scenes": [{"name": "scene", "nodes": list(range(len(nodes))), "extras": meta}],
        "nodes": nodes,
        "meshes": meshes,
        "accessors": builder.accessors,
        "bufferViews": builder.views,
        "buffers": [{"byteLength": 0}],
    }
    while len(builder.blob) % 4:
        builder.blob.append(0)
    gltf["buffers"][0]["byteLength"] = len(builder.blob)
    text = json.dumps(gltf, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + len(builder.blob)
    tmp = path.with_name(f".tmp{os.getpid()}-{path.name}")
    with open(tmp, "wb") as fh:
        fh.write(struct.pack("<4sII", b"glTF", 2, total))
        fh.write(struct.pack("<I4s", len(text), b"JSON"))
        fh.write(text)
        fh.write(struct.pack("<I4s", len(builder.blob), b"BIN\x00"))
        fh.write(bytes(builder.blob))
    os.replace(tmp, path)


def export_scene(
    objects, out_dir: Path, options: ExportOptions | None = None, metadata: dict | None = None
) -> ExportResult:
    """Write ``objects`` (``models.scene.run.ObjectResult`` sequence, e.g.
    ``ReconstructionResult.objects``) under ``out_dir``: artifacts {"objects/NN/mesh.glb": path,
    ..., "scene.glb": path} and a report {"objects": {name: export report}}."""
    out_dir = Path(out_dir)
    options = ExportOptions() if options is None else options
    artifacts: dict[str, Path] = {}
    reports = {}
    base = dict(metadata or {})
    for obj in objects:
        folder = f"objects/{obj.record.index:02d}"
        meta = {**base, "object": obj.record.to_dict()}
        result = export(obj.mesh, out_dir / folder, options, meta)
        for name, path in result.artifacts.items():
            artifacts[f"{folder}/{name}"] = path
        reports[obj.record.name] = result.report
    scene_path = out_dir / "scene.glb"
    write_scene_glb(
        [(o.record.name, o.mesh) for o in objects],
        scene_path,
        {**base, "objects": [o.record.to_dict() for o in objects]},
    )
    artifacts["scene.glb"] = scene_path
    return ExportResult(artifacts, {"objects": reports})
