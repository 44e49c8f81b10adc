"""Stage checkpoints: what a run of a job has completed, kept so that a retried attempt resumes.

The worker runs a job in three stages (``STAGES``), each ending in a durable output:

- ``load``: the parsed scan, ``<attempt>/load/cloud.npz``;
- ``reconstruct``: ``models.reconstruct.reconstruct``'s whole result (mesh, completed cloud,
  objects, metrics, timings), ``<attempt>/reconstruct/result.npz``;
- ``write``: the exported artifacts (meshes, LODs, preview, metrics.json) under
  ``<attempt>/write/``, the prefix that ``ArtifactStore.publish`` then copies to
  ``jobs/<id>/published/<attempt>/`` with its manifest last.

(The pipeline itself is one call into ``models/``, so its inner stages -- clean, normals, the
method -- are one worker stage.) A completed stage is recorded on the job row
(``Job.checkpoints``, written only under the attempt's live lease by ``jobs.record_checkpoints``)
as ``{"fingerprint", "objects": {name: {"key", "size", "sha256"}}, "data"}``. A later attempt
of the same run (after a killed worker or an expired lease) reuses a stage only when its
fingerprint (a digest of everything the stage's output depends on) matches and every object is
still in the store with its recorded size and SHA-256 (``verified``); otherwise it runs the stage
again. Each attempt writes under its own prefix, so a stale attempt never overwrites what a live
one reuses. ``load`` and ``reconstruct`` outputs are kept only when the stage took at least
``Settings.stage_cache_min_seconds`` (a quick stage is cheaper to redo than to store).
Checkpoints are cleared when the job ends (``finish_job``, or the reaper failing it); a restart
starts afresh. An attempt's directory is deleted once no attempt can use it (``attempts_in_use``):
when the job ends, when its attempt ends without the lease, and when the reaper takes its lease.

Arrays are stored as ``.npz`` without pickles (``allow_pickle=False``) and everything else as
JSON in the same file, so a checkpoint read back from a shared bucket can never run code.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
from typing import Any

import numpy as np

from models.export.frame import DEFAULT_FRAME, UpFrame
from models.pipeline import ReconstructionResult
from models.scene.cluster import SceneObject
from models.scene.run import ObjectResult
from models.structures import Mesh, PointCloud
from worker import jobs
from worker.artifacts import ArtifactStore, attempt_prefix

#: the worker's stages, in order
STAGES = ("load", "reconstruct", "write")

CLOUD_ARRAYS = (
    "points",
    "normals",
    "colors",
    "intensity",
    "offset",
    "scanner_positions",
    "scan_index",
    "no_return_directions",
    "no_return_scan_index",
)


def fingerprint(*parts) -> str:
    """A digest of what a stage's output depends on (JSON-able parts)."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def stage_prefix(attempt: str, stage: str) -> str:
    """``jobs/<id>/attempts/<n>-<owner>/<stage>``: where one attempt keeps one stage's output."""
    return f"{attempt}/{stage}"


def attempt_of(key: str) -> str:
    """``jobs/<id>/attempts/<n>-<owner>/<stage>/<name>`` -> ``jobs/<id>/attempts/<n>-<owner>``."""
    return "/".join(key.split("/")[:4])


def attempts_in_use(job: jobs.Job) -> set[str]:
    """The attempt directories of ``job`` (its row as just read) whose files a run may still use:
    those its recorded checkpoints point into, and the lease holder's own while the job runs. Every
    other attempt has lost its lease for good (a lease never goes back to an owner that lost it,
    and only the lease holder records checkpoints), so its files are garbage.
    """
    used = {
        attempt_of(entry["key"])
        for record in (job.checkpoints or {}).values()
        for entry in record.get("objects", {}).values()
    }
    if job.status == jobs.RUNNING and job.lease_owner:
        used.add(attempt_prefix(job.id, job.attempts, job.lease_owner))
    return used


def checkpoint(fingerprint: str, objects: dict[str, dict], data: dict | None = None) -> dict:
    """A completed stage's record for ``Job.checkpoints``."""
    return {
        "fingerprint": fingerprint,
        "objects": {
            name: {"key": o["key"], "size": o["size"], "sha256": o["sha256"]} for name, o in objects.items()
        },
        "data": data or {},
    }


def verified(store: ArtifactStore, record: dict | None, fingerprint: str) -> dict | None:
    """``record`` if it belongs to ``fingerprint`` and every object it names is intact in the
    store (same size and SHA-256), else None: the stage must run again.
    """
    if not record or record.get("fingerprint") != fingerprint:
        return None
    for entry in record.get("objects", {}).values():
        try:
            size, sha = store.stat(entry["key"])
        except FileNotFoundError:
            return None
        if size != entry["size"] or sha != entry["sha256"]:
            return None
    return record


# --------------------------------------------------------------------------- encoding


def _header(arrays: dict, header: dict) -> bytes:
    buffer = io.BytesIO()
    encoded = json.dumps(header, default=_json_default, allow_nan=True).encode()
    np.savez(buffer, header=np.frombuffer(encoded, dtype=np.uint8), **arrays)
    return buffer.getvalue()


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def _cloud_parts(cloud: PointCloud, prefix: str) -> tuple[dict, dict]:
    arrays = {
        f"{prefix}{name}": getattr(cloud, name) for name in CLOUD_ARRAYS if getattr(cloud, name) is not None
    }
    return arrays, {"units": cloud.units, "source_format": cloud.source_format, "meta": cloud.meta}


def _cloud_from(data, prefix: str, header: dict) -> PointCloud:
    arrays = {name: data[f"{prefix}{name}"] for name in CLOUD_ARRAYS if f"{prefix}{name}" in data.files}
    return PointCloud(
        **arrays, units=header["units"], source_format=header["source_format"], meta=header["meta"]
    )


def _mesh_parts(mesh: Mesh, prefix: str) -> tuple[dict, dict]:
    arrays = {f"{prefix}vertices": mesh.vertices, f"{prefix}faces": mesh.faces}
    if mesh.vertex_normals is not None:
        arrays[f"{prefix}vertex_normals"] = mesh.vertex_normals
    names = sorted(mesh.vertex_attributes)
    arrays.update({f"{prefix}attr{i}": np.asarray(mesh.vertex_attributes[n]) for i, n in enumerate(names)})
    return arrays, {"units": mesh.units, "attributes": names}


def _mesh_from(data, prefix: str, header: dict) -> Mesh:
    normals = data[f"{prefix}vertex_normals"] if f"{prefix}vertex_normals" in data.files else None
    return Mesh(
        vertices=data[f"{prefix}vertices"],
        faces=data[f"{prefix}faces"],
        vertex_normals=normals,
        vertex_attributes={n: data[f"{prefix}attr{i}"] for i, n in enumerate(header["attributes"])},
        units=header["units"],
    )


def encode_cloud(cloud: PointCloud) -> bytes:
    """A point cloud as one ``.npz`` (arrays and a JSON header), no pickles."""
    arrays, header = _cloud_parts(cloud, "")
    return _header(arrays, header)


def decode_cloud(path) -> PointCloud:
    """The point cloud of an ``.npz`` written by ``encode_cloud``."""
    with np.load(path, allow_pickle=False) as data:
        return _cloud_from(data, "", json.loads(data["header"].tobytes()))


def encode_result(result: ReconstructionResult) -> bytes:
    """``ReconstructionResult`` -> one ``.npz`` (arrays + a JSON header), no pickles."""
    arrays, mesh_header = _mesh_parts(result.mesh, "mesh.")
    header: dict = {
        "mesh": mesh_header,
        "metrics": result.metrics,
        "timings": result.timings,
        "completed": None,
        "objects": [],
        "up": result.up.to_dict(),
    }
    if result.completed is not None:
        cloud_arrays, header["completed"] = _cloud_parts(result.completed, "completed.")
        arrays.update(cloud_arrays)
    for i, obj in enumerate(result.objects or ()):
        obj_arrays, obj_mesh = _mesh_parts(obj.mesh, f"object{i}.")
        arrays.update(obj_arrays)
        header["objects"].append(
            {"record": dataclasses.asdict(obj.record), "mesh": obj_mesh, "metrics": obj.metrics}
        )
    return _header(arrays, header)


def _scene_object(record: dict[str, Any]) -> SceneObject:
    """A scene object's record from its JSON form (its coordinate lists back to tuples)."""
    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in record.items()}
    return SceneObject(**fields)


def decode_result(path) -> ReconstructionResult:
    """The ``ReconstructionResult`` of an ``.npz`` written by ``encode_result``."""
    with np.load(path, allow_pickle=False) as data:
        header = json.loads(data["header"].tobytes())
        completed = header["completed"]
        objects = tuple(
            ObjectResult(
                record=_scene_object(item["record"]),
                mesh=_mesh_from(data, f"object{i}.", item["mesh"]),
                metrics=item["metrics"],
            )
            for i, item in enumerate(header["objects"])
        )
        return ReconstructionResult(
            mesh=_mesh_from(data, "mesh.", header["mesh"]),
            metrics=header["metrics"],
            completed=None if completed is None else _cloud_from(data, "completed.", completed),
            timings=header["timings"],
            objects=objects,
            # a checkpoint written before the frame was kept has none: the default frame
            up=UpFrame.from_dict(header["up"]) if "up" in header else DEFAULT_FRAME,
        )


def save(store: ArtifactStore, key: str, data: bytes) -> dict:
    """Store one checkpoint object; returns its ``{"key", "size", "sha256"}``."""
    size, sha = store.put_bytes(key, data)
    return {"key": key, "size": size, "sha256": sha}
