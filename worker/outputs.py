"""A finished reconstruction's files: the exports, the completed cloud, the preview and the
metrics document, stored under an attempt's prefix, then published where the job's row points.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path, PurePosixPath

import numpy as np

from models.export import EXPORTERS, ExportOptions, export, media_type
from models.io import write_cloud
from models.pipeline import ReconstructionResult
from models.scene.export import export_scene
from worker import jobs
from worker.artifacts import ArtifactStore, job_prefix
from worker.preview import render_preview
from worker.submit import DEFAULT_OUTPUTS

#: media types of the artifacts that are not meshes; every other name goes by ``models.export.media_type``
MEDIA_TYPES = {
    "metrics.json": "application/json",
    "preview.png": "image/png",
}


def artifact_media_type(name: str) -> str:
    """``metrics.json`` -> application/json; ``mesh_lod1.usdz``, ``completed.ply`` by their extension."""
    return MEDIA_TYPES.get(name) or media_type(name)


def export_options_for(options: dict) -> ExportOptions:
    """A job row's stored options as ``models.export.ExportOptions``: the mesh formats among its
    ``outputs`` (in the caller's order) and ``faces``/``lod``/``smooth``/``center`` (defaults when a
    row predates them).
    """
    outputs = options.get("outputs") or DEFAULT_OUTPUTS
    return ExportOptions(
        formats=tuple(name for name in outputs if name in EXPORTERS),
        faces=options.get("faces"),
        lod=bool(options.get("lod", False)),
        smooth=int(options.get("smooth") or 0),
        center=bool(options.get("center", False)),
    )


def jsonable(value):
    """Metrics as plain JSON: numpy scalars/arrays to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def write_outputs(
    job: jobs.Job, result: ReconstructionResult, store: ArtifactStore, prefix: str, scratch: Path
) -> dict:
    """Export the mesh (``models.export.export`` into ``scratch``), add completed/preview/metrics,
    and store every file under ``prefix`` (the attempt's ``write`` stage).
    """
    outputs = set(job.options.get("outputs") or DEFAULT_OUTPUTS)
    metrics = jsonable(result.metrics or {})
    timings = jsonable(result.timings or {})
    files: dict[str, Path] = {}
    export_report: dict | None = None
    # GLB/USD stand the mesh on the scan's up direction the pipeline found
    options = dataclasses.replace(export_options_for(job.options), up=result.up)
    if options.formats:
        # carried inside every file that can hold it (GLB extras, USD customData, PLY/OBJ comments)
        metadata = {
            "generator": "c2r3d",
            "job_id": job.id,
            "method": job.method,
            "source": job.input_name,
            "job_metadata": dict(job.meta or {}),
            "metrics": metrics,
        }
        exported = export(result.mesh, scratch / "export", options, metadata)
        files.update(exported.artifacts)
        export_report = exported.report
        timings["export"] = round(export_report["seconds"]["total"], 3)
        if result.objects:
            # mode=all: objects/NN/mesh.<ext> (+ LODs) per object and scene.glb, in the scan's frame
            # (no centring, as the CLI); mesh.<ext> above stays the union of all objects
            started = time.perf_counter()
            scene = export_scene(
                result.objects,
                scratch / "scene",
                dataclasses.replace(options, center=False),
                {k: v for k, v in metadata.items() if k != "metrics"},
            )
            files.update(scene.artifacts)
            export_report = {**export_report, "scene": scene.report}
            timings["export_scene"] = round(time.perf_counter() - started, 3)
    if "completed" in outputs and result.completed is not None:
        files["completed.ply"] = scratch / "completed.ply"
        write_cloud(result.completed, files["completed.ply"], format="ply")
    if "preview" in outputs:
        files["preview.png"] = scratch / "preview.png"
        render_preview(result.mesh.vertices, result.mesh.faces, files["preview.png"])
    if "metrics" in outputs:
        files["metrics.json"] = scratch / "metrics.json"
        # the summary first, as in the CLI's metrics.json (service.schemas.JobMetricsDocument)
        document = {
            "summary": metrics.get("summary"),
            "job_id": job.id,
            "method": job.method,
            "options": job.options,
            "input": job.input_name,
            "metrics": metrics,
            "timings": timings,
            "export": export_report,
            "artifacts": sorted(files),
        }
        files["metrics.json"].write_text(json.dumps(document, indent=2))
    artifacts = {}
    for name, path in files.items():
        key = f"{prefix}/{name}"
        size, sha = store.put_file(key, path, move=True)
        artifacts[name] = {"key": key, "size": size, "sha256": sha, "media_type": artifact_media_type(name)}
    return {"artifacts": artifacts, "metrics": metrics, "timings": timings}


def published_prefix(job_id: str, write_prefix: str) -> str:
    """``jobs/<id>/published/<n>-<owner>``: where the attempt whose ``write`` stage is reused is
    published (the same place for every attempt of the run that reuses it, so ``publish``'s
    first-publisher-wins makes a repeated publish a no-op).
    """
    return f"{job_prefix(job_id)}/published/{PurePosixPath(write_prefix).parent.name}"


def publish(job_id: str, store: ArtifactStore, write: dict) -> dict:
    """Copy the ``write`` stage's files to the published prefix (manifest last) and return the
    row's artifact records, pointing at the published copies; the copies are checked against
    the digests the ``write`` stage recorded.
    """
    source = write["data"]["prefix"]
    manifest = store.publish(source, published_prefix(job_id, source))
    artifacts = {}
    for name, produced in write["data"]["artifacts"].items():
        copy = manifest.get(name)
        if copy is None or (copy["size"], copy["sha256"]) != (produced["size"], produced["sha256"]):
            raise RuntimeError(f"published {name!r} differs from the attempt's file (another publisher?)")
        artifacts[name] = {**produced, "key": copy["key"]}
    return artifacts
