"""Artifacts of a scene reconstruction: one folder per object and one scene GLB.

Layout (names relative to the output folder, as the service stores them):

- ``objects/NN/mesh.<ext>`` (and ``mesh_lod<k>.<ext>``): each object through
  ``models.export.export`` with the caller's ``ExportOptions``, NN = the object's index (00 = the
  largest), the object's record (name, bbox, point count) in the file's metadata;
- ``scene.glb``: every object as its own named node (``object_00``, ...; its record and metrics
  in the node's ``extras``) under one root that stands the scan upright, in metres and in the
  scan's frame (a far-away scene gets one float64 origin on every node, as ``models.export.gltf``
  does for single meshes), and optionally the removed floor as a node ``floor``. It carries the
  objects at full resolution (the per-object files carry the decimated levels).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from models.errors import InvalidInput
from models.export import ExportOptions, ExportResult, export, json_safe
from models.export.frame import DEFAULT_FRAME, UpFrame
from models.export.gltf import DEFAULT_MATERIAL, _Builder, _primitive, generator, root_node, write_document
from models.export.metadata import GENERATOR
from models.export.units import float32_origin, scale_to_metres
from models.postprocess.lod import with_normals
from models.structures import Mesh

#: the per-object metrics a scene node's ``extras`` carry (the full set is in metrics.json)
NODE_METRICS = ("method", "units", "used_points", "mesh", "input_fidelity")


def write_scene_glb(
    objects: list[tuple[str, Mesh]],
    path: Path,
    metadata: dict,
    *,
    node_extras: Mapping[str, dict] | None = None,
    floor: Mesh | None = None,
    frame: UpFrame = DEFAULT_FRAME,
) -> None:
    """One GLB at ``path`` with a named node per (name, mesh) under the up-rotation root
    (``models.export.gltf.root_node``); meshes in any known units (scaled to metres here), all in
    one frame. ``node_extras[name]`` becomes that node's ``extras``; ``floor``, when given, is
    one more node named ``floor``.
    """
    if not objects:
        raise InvalidInput("a scene needs at least one object", code="empty_mesh")
    named = list(objects) + ([("floor", floor)] if floor is not None else [])
    # every object carries NORMAL, as every single-object GLB does: viewers shade by it
    metres = [(name, with_normals(scale_to_metres(mesh)[0])) for name, mesh in named]
    origin = float32_origin(np.concatenate([np.asarray(m.vertices, dtype=np.float64) for _, m in metres]))
    builder = _Builder()
    meshes, nodes = [], [root_node(frame, list(range(1, len(metres) + 1)))]
    for k, (name, mesh) in enumerate(metres):
        meshes.append(
            {
                "name": name,
                "primitives": [_primitive(builder, mesh, origin)],
                "extras": {"faces": int(len(mesh.faces)), "vertices": int(len(mesh.vertices))},
            }
        )
        node: dict = {"name": name, "mesh": k}
        extras = (node_extras or {}).get(name)
        if extras:
            node["extras"] = json_safe(extras)
        if np.any(origin != 0.0):
            node["translation"] = [float(x) for x in origin]
        nodes.append(node)
    meta = json_safe(
        {"generator": GENERATOR, **metadata, "units": "m", "frame": "scan", "up": frame.to_dict()}
    )
    gltf = {
        "asset": {"version": "2.0", "generator": generator()},
        "scene": 0,
        "scenes": [{"name": "scene", "nodes": [0], "extras": meta}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": [DEFAULT_MATERIAL],
    }
    tmp = path.with_name(f".tmp{os.getpid()}-{path.name}")
    try:
        write_document(tmp, gltf, builder)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def floor_mesh(metrics: dict, objects, margin: float = 0.1) -> Mesh | None:
    """The floor that scene clean-up removed, as a rectangle on its plane under the objects'
    bounding boxes (``margin`` of their footprint added each side), facing up; None without one.
    ``metrics``: a scene reconstruction's metrics (plane in the local frame, ``offset``).
    """
    planes = [p for p in metrics.get("scene", {}).get("clean", {}).get("planes", []) if p["kind"] == "floor"]
    if not planes or not objects:
        return None
    normal = np.asarray(planes[0]["normal"], dtype=np.float64)
    offset = np.asarray(metrics.get("offset", (0.0, 0.0, 0.0)), dtype=np.float64)
    origin = -planes[0]["d"] * normal + offset
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    corners = np.concatenate(
        [
            np.array(np.meshgrid(*zip(o.record.bbox_min, o.record.bbox_max, strict=True))).reshape(3, -1).T
            for o in objects
        ]
    )
    su, sv = (corners - origin) @ u, (corners - origin) @ v
    pad_u, pad_v = margin * (su.max() - su.min()), margin * (sv.max() - sv.min())
    lo_u, hi_u, lo_v, hi_v = su.min() - pad_u, su.max() + pad_u, sv.min() - pad_v, sv.max() + pad_v
    quad = np.array(
        [origin + a * u + b * v for a, b in ((lo_u, lo_v), (hi_u, lo_v), (hi_u, hi_v), (lo_u, hi_v))]
    )
    # u x v = normal, so (0, 1, 2) runs counter-clockwise seen from the up side
    faces = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
    normals = np.tile(normal.astype(np.float32), (4, 1))
    return Mesh(vertices=quad, faces=faces, vertex_normals=normals, units=objects[0].mesh.units)


def export_scene(
    objects,
    out_dir: Path,
    options: ExportOptions | None = None,
    metadata: dict | None = None,
    *,
    floor: Mesh | None = None,
) -> ExportResult:
    """Write ``objects`` (``models.scene.run.ObjectResult`` sequence, e.g.
    ``ReconstructionResult.objects``) under ``out_dir``: artifacts {"objects/NN/mesh.glb": path,
    ..., "scene.glb": path} and a report {"objects": {name: export report}}. ``scene.glb`` holds
    each object's record and metrics in its node's ``extras``, and ``floor`` (``floor_mesh``) as
    a node of its own when given.
    """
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
        node_extras={
            o.record.name: {
                "object": o.record.to_dict(),
                "metrics": {k: o.metrics[k] for k in NODE_METRICS if k in o.metrics},
            }
            for o in objects
        },
        floor=floor,
        frame=options.up,
    )
    artifacts["scene.glb"] = scene_path
    return ExportResult(artifacts, {"objects": reports})
