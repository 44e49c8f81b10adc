"""Scene mode of the pipeline: region of interest, clean-up, object separation, one
reconstruction per object, all in the scan's units and true frame.

``models.reconstruct.reconstruct`` hands a cloud here when ``options.crop``, ``options.roi`` or
an active ``options.scene`` is set; this module calls ``models.pipeline.reconstruct_object`` for
each object with the scene options cleared, so every object goes through exactly the
single-object pipeline (its own normalisation, normals, method, tiling and metrics).

Modes: ``single`` reconstructs everything left after the region and clean-up as one object (the
default: the region and clean-up alone); ``largest`` keeps the object with the most points;
``all`` reconstructs every object above the debris limits and returns them in
``ReconstructionResult.objects`` (the result's ``mesh`` is then their union, for callers that
want one file). Objects are named ``object_00`` (the largest) onwards.

Order of work, cheapest first: the region is applied to the full cloud (vectorised, chunked) before
anything else, so a crop of a 50 M point scan costs one pass; then the scene stages see at most
``scene.max_points`` points (seeded subsample); each object then gets the pipeline's own
``max_points``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from models.errors import InvalidInput
from models.methods import ProgressFn, no_progress
from models.metrics import mesh_quality
from models.metrics.solidity import solidity
from models.pipeline import ReconstructionResult, ReconstructOptions, metrics_summary, reconstruct_object
from models.preprocess.sight import SightLines, build_sight_lines, config_for
from models.preprocess.up import infer_up
from models.scene.cleanup import clean_scene
from models.scene.cluster import SceneObject, segment_objects
from models.scene.config import SceneConfig
from models.scene.region import apply_region
from models.structures import Mesh, PointCloud


@dataclass(frozen=True)
class ObjectResult:
    """One reconstructed object of a scene."""

    record: SceneObject
    """name, point count, bounding box (true frame)"""
    mesh: Mesh
    """vertices (V, 3) float64 in the scan's units and true frame"""
    metrics: dict
    """the single-object pipeline's metrics for this object"""


def combine_meshes(meshes: list[Mesh], units: str) -> Mesh:
    """One mesh holding every mesh's faces (vertices renumbered); each stays its own component."""
    if not meshes:
        return Mesh(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), dtype=np.int64), units=units)
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(
        vertices=np.concatenate([m.vertices for m in meshes]),
        faces=np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]),
        units=units,
    )


def prepare_scene(
    cloud: PointCloud, options, progress: ProgressFn = no_progress
) -> tuple[list[tuple[SceneObject | None, PointCloud]], dict, SightLines | None]:
    """Region, clean-up and separation: [(record or None for mode single, object cloud)], the
    scene report, and the lines of sight of every return in the region (floor, walls and the
    other objects see space empty around each object too; None without usable poses or with
    ``sight_lines=off``). ``options`` is a ``models.pipeline.ReconstructOptions``.
    """
    scene: SceneConfig = options.scene
    report: dict = {"mode": scene.mode}
    t = time.perf_counter()
    progress("region", 0.0)
    cloud, report["region"] = apply_region(cloud, options.crop, options.roi)
    report["seconds"] = {"region": time.perf_counter() - t}
    progress("region", 1.0)
    if not scene.active:
        return [(None, cloud)], report, None
    t = time.perf_counter()
    progress("scene", 0.0)
    if scene.max_points is not None and len(cloud) > scene.max_points:
        pick = np.random.default_rng(options.seed).choice(len(cloud), scene.max_points, replace=False)
        cloud = cloud.select(np.sort(pick))
    report["scene_points"] = len(cloud)
    # before clean-up drops the floor: its returns say where space above it was seen empty; a
    # scanner standing inside the scene's bounding box is the normal case here
    sight = (
        build_sight_lines(cloud, config_for(options.sight_lines), inside_allowed=True)
        if options.sight_lines != "off"
        else None
    )
    report["sight_lines"] = {"built": sight is not None, "views": len(sight.views) if sight else 0}
    cloud, clean_report = clean_scene(cloud, scene.clean)
    report["clean"] = clean_report.to_dict()
    report["seconds"]["clean"] = time.perf_counter() - t
    progress("scene", 0.5)
    if len(cloud) < options.min_points:
        raise InvalidInput(
            f"scene clean-up left {len(cloud)} points (at least {options.min_points} are needed)",
            code="too_few_points",
            details=report["clean"],
        )
    if scene.mode == "single":
        progress("scene", 1.0)
        return [(None, cloud)], report, sight
    t = time.perf_counter()
    records, index, cluster_report = segment_objects(cloud, scene.cluster)
    report["cluster"] = cluster_report
    report["objects"] = [r.to_dict() for r in records]
    report["seconds"]["cluster"] = time.perf_counter() - t
    progress("scene", 1.0)
    if not records:
        raise InvalidInput(
            "no object above the debris limits was found in the scene",
            code="no_objects",
            details=cluster_report,
        )
    chosen = records[:1] if scene.mode == "largest" else records
    return [(r, cloud.select(np.flatnonzero(index == r.index))) for r in chosen], report, sight


def reconstruct_scene(
    cloud: PointCloud, options: ReconstructOptions, progress: ProgressFn = no_progress
) -> ReconstructionResult:
    """The scene path of ``models.reconstruct.reconstruct`` (see the module docstring); returns a
    ``ReconstructionResult`` whose ``objects`` hold one ``ObjectResult`` per object in mode
    ``all`` (empty otherwise).
    """
    start = time.perf_counter()
    parts, report, sight = prepare_scene(cloud, options, progress)
    floors = [p["normal"] for p in report.get("clean", {}).get("planes", []) if p["kind"] == "floor"]
    up = infer_up(cloud, options.scene.clean.up, floors[0] if floors else None)
    single = replace(options, crop=None, roi=None, scene=SceneConfig(), scene_sight=sight)
    if options.scene.mode != "all":
        record, part = parts[0]
        result = reconstruct_object(part, single, progress)
        if record is not None:
            report["selected"] = record.to_dict()
        metrics = {**result.metrics, "scene": report, "up": up.to_dict()}
        timings = {**result.timings, "scene": time.perf_counter() - start - result.timings["total"]}
        timings["total"] = time.perf_counter() - start
        metrics["timings"] = timings
        return replace(result, metrics=metrics, timings=timings, up=up)
    # one reconstruction per object; the reference (one mesh of one part) cannot apply to each
    per_object = replace(single, reference=None)
    objects: list[ObjectResult] = []
    failures = []
    for k, (record, part) in enumerate(parts):
        assert record is not None  # only the "single" mode yields a part without a record

        def sub_progress(stage: str, fraction: float, k=k) -> None:
            progress("reconstruct", (k + min(max(fraction, 0.0), 1.0) / 2) / len(parts))

        try:
            result = reconstruct_object(part, per_object, sub_progress)
        except InvalidInput as exc:  # a degenerate object (a flat sign, a pole) is skipped, not fatal
            failures.append({"object": record.name, "error": str(exc), "code": exc.code})
            continue
        objects.append(ObjectResult(record=record, mesh=result.mesh, metrics=result.metrics))
    if not objects:
        raise InvalidInput(
            "no object of the scene could be reconstructed", code="no_objects", details={"failures": failures}
        )
    mesh = combine_meshes([o.mesh for o in objects], cloud.units)
    offset = np.asarray(cloud.offset, dtype=np.float64)
    local = replace(mesh, vertices=mesh.vertices - offset)
    report["failed_objects"] = failures
    total = time.perf_counter() - start
    timings = {"scene": total - sum(o.metrics["timings"]["total"] for o in objects), "total": total}
    metrics = {
        "method": objects[0].metrics["method"],
        "resolution": options.resolution,
        "units": cloud.units,
        "offset": offset.tolist(),
        "input_points": len(cloud),
        "mesh": mesh_quality(local),
        "scene": report,
        "up": up.to_dict(),
        "objects": [{"name": o.record.name, **o.record.to_dict(), "metrics": o.metrics} for o in objects],
        "timings": timings,
    }
    metrics["solidity"] = solidity(local, cloud.units, metrics["mesh"])
    metrics["method_choice"] = objects[0].metrics["method_choice"]
    metrics["run"] = objects[0].metrics["run"]
    metrics = {"summary": metrics_summary(metrics), **metrics}
    return ReconstructionResult(
        mesh=mesh, metrics=metrics, completed=None, timings=timings, objects=tuple(objects), up=up
    )
