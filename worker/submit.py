"""Submission: check the input, store it durably, insert the QUEUED row, then send the task.

The order is the reliability guarantee: the input file is fsynced into the artifact store and
the row committed *before* the task is sent, and the API answers 202 only after that, so an
accepted job is never lost. If sending fails the row stays QUEUED and the reaper sends it
again (``Settings.requeue_queued_after_seconds``); a duplicate message is harmless because the
worker's claim (``worker.jobs.claim_job``) decides.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from models.errors import InvalidInput
from models.export import EXPORTERS
from worker import jobs
from worker.artifacts import ArtifactStore, input_key
from worker.errors import ExceedsCapacity, RateLimited
from worker.settings import Settings
from worker.webhooks import check_callback_url

log = logging.getLogger(__name__)

TaskSender = Callable[[str], None]
"""sends the reconstruction task for a job id"""

HEAD_BYTES = 64 * 1024

#: output names a caller may ask for -> artifact file name (LOD 0; ``lod`` adds ``mesh_lod<k>.<ext>``);
#: the mesh formats are exactly ``models.export.EXPORTERS``
OUTPUTS = {
    **{name: f"mesh.{exporter.extension}" for name, exporter in EXPORTERS.items()},
    "completed": "completed.ply",
    "metrics": "metrics.json",
    "preview": "preview.png",
}

#: reference-mesh formats accepted for evaluation
MESH_FORMATS = frozenset({"ply", "obj", "stl", "off", "glb"})


@dataclass(frozen=True)
class StagedFile:
    """An uploaded file on local disk (moved into the store) or one already in the store (``key``)."""

    filename: str
    size: int
    sha256: str
    path: Path | None = None
    key: str | None = None


@dataclass(frozen=True)
class JobRequest:
    """Validated options of one job (``service.schemas.ReconstructCreate`` produces it)."""

    method: str
    options: dict = field(default_factory=dict)
    """resolution, completion, outputs, faces, lod, smooth, center, units, seed, max_points, and the
    scene options off their defaults (keys of ``models.scene.options.SCENE_DEFAULTS``: crop, roi,
    mode, ...; the worker maps them with ``scene_options_from``)"""
    meta: dict = field(default_factory=dict)
    callback_url: str | None = None


@dataclass(frozen=True)
class InputInfo:
    format: str
    points: int
    """points read (exact when parsed, estimated from the size otherwise)"""
    parsed: bool


@dataclass(frozen=True)
class Estimate:
    """Pre-flight estimate of one job's peak memory and run time on a worker."""

    memory_bytes: int
    seconds: float

    def as_dict(self) -> dict:
        return {"memory_bytes": self.memory_bytes, "seconds": round(self.seconds, 1)}


def request_hash(parts: dict) -> str:
    """Digest of a request (options + file digests) for Idempotency-Key comparison."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def _local(store: ArtifactStore, staged: StagedFile) -> Path:
    return staged.path if staged.path is not None else store.local_path(staged.key)


def inspect_input(path: Path, filename: str, size: int, settings: Settings) -> InputInfo:
    """Recognise the format from the head bytes, then parse small files fully (bad files fail before the 202)."""
    from models.io import detect_format, read_cloud

    with open(path, "rb") as fh:
        head = fh.read(HEAD_BYTES)
    fmt = detect_format(head, filename)
    if size > settings.parse_check_max_bytes:
        # a full parse of a multi-GB scan belongs to the worker; ~16 bytes per point is the densest encoding
        return InputInfo(format=fmt, points=max(1, size // 16), parsed=False)
    cloud = read_cloud(path, format=fmt, max_points=settings.max_points)
    if len(cloud) == 0:
        raise InvalidInput("the file holds no points", code="no_points")
    return InputInfo(format=fmt, points=len(cloud), parsed=True)


def inspect_reference(path: Path, filename: str) -> str:
    from models.io import detect_format, read_mesh

    with open(path, "rb") as fh:
        head = fh.read(HEAD_BYTES)
    fmt = detect_format(head, filename)
    if fmt not in MESH_FORMATS:
        raise InvalidInput(
            f"reference must be a mesh ({', '.join(sorted(MESH_FORMATS))}), got {fmt}",
            code="unsupported_format",
            details={"format": fmt},
        )
    read_mesh(path, format=fmt)
    return fmt


def estimate_job(points: int, resolution: int, settings: Settings) -> Estimate:
    """A deliberately conservative model (assumed, not fitted; see docs/service.md):

    memory = 0.5 GB process + 400 B per point (cloud, kd-tree, normals, copies)
             + 12 B per grid cell (float32 occupancy, marching-cubes workspace)
    seconds = 20 s + 40 us per point + 0.2 us per grid cell
    """
    points = min(points, settings.max_points)
    cells = resolution**3
    memory = int(512 * 1024**2 + 400 * points + 12 * cells)
    seconds = 20.0 + 4e-5 * points + 2e-7 * cells
    return Estimate(memory_bytes=memory, seconds=seconds)


def preflight(points: int, resolution: int, settings: Settings) -> Estimate:
    """Refuse a job that cannot fit a worker, instead of letting it die out of memory."""
    estimate = estimate_job(points, resolution, settings)
    limits = {"memory_bytes": settings.worker_memory_bytes, "seconds": settings.task_time_limit}
    if estimate.memory_bytes > limits["memory_bytes"] or estimate.seconds > limits["seconds"]:
        raise ExceedsCapacity(
            f"the job needs about {estimate.memory_bytes / 1024**3:.1f} GiB and {estimate.seconds:.0f} s; "
            f"a worker has {limits['memory_bytes'] / 1024**3:.1f} GiB and {limits['seconds']} s "
            "(lower the resolution or max_points, or split the scan)",
            details={"estimate": estimate.as_dict(), "limits": limits},
        )
    return estimate


def check_method(name: str) -> None:
    from models.pipeline import get_method

    get_method(name)


def _check_active(session: Session, tenant: str, new: int, settings: Settings) -> None:
    active = jobs.active_jobs(session, tenant)
    if active + new > settings.max_active_jobs_per_tenant:
        raise RateLimited(
            f"tenant {tenant!r} has {active} active jobs; the cap is {settings.max_active_jobs_per_tenant}",
            retry_after=30,
            code="too_many_active_jobs",
        )


@dataclass(frozen=True)
class _Prepared:
    request: JobRequest
    scan: StagedFile
    info: InputInfo
    reference: StagedFile | None
    reference_format: str | None
    estimate: Estimate


def prepare(
    request: JobRequest,
    scan: StagedFile,
    reference: StagedFile | None,
    store: ArtifactStore,
    settings: Settings,
) -> _Prepared:
    """Every check that can refuse a job, run before anything is stored."""
    check_method(request.method)
    if request.callback_url:
        check_callback_url(
            request.callback_url,
            allow_private=settings.webhook_allow_private,
            allowed_networks=settings.webhook_allowed_networks,
        )
    unknown = set(request.options.get("outputs", [])) - set(OUTPUTS)
    if unknown:
        raise InvalidInput(
            f"unknown outputs {sorted(unknown)}; valid: {sorted(OUTPUTS)}", code="invalid_option"
        )
    info = inspect_input(_local(store, scan), scan.filename, scan.size, settings)
    ref_format = inspect_reference(_local(store, reference), reference.filename) if reference else None
    resolution = int(request.options.get("resolution", 128))
    estimate = preflight(info.points, resolution, settings)
    return _Prepared(request, scan, info, reference, ref_format, estimate)


def _store(store: ArtifactStore, key_prefix_job: str, staged: StagedFile) -> str:
    if staged.key is not None:
        return staged.key
    key = input_key(key_prefix_job, staged.filename)
    store.put_file(key, staged.path, move=True)
    return key


def _insert(
    session: Session,
    store: ArtifactStore,
    p: _Prepared,
    tenant: str,
    settings: Settings,
    batch_id: str | None,
) -> jobs.Job:
    job_id = jobs.new_id()
    scan_key = _store(store, job_id, p.scan)
    ref_key = _store(store, f"{job_id}/reference", p.reference) if p.reference else None
    return jobs.create_job(
        session,
        id=job_id,
        tenant=tenant,
        batch_id=batch_id,
        method=p.request.method,
        options=p.request.options,
        meta=p.request.meta,
        input_key=scan_key,
        input_name=p.scan.filename,
        input_format=p.info.format,
        input_bytes=p.scan.size,
        input_sha256=p.scan.sha256,
        reference_key=ref_key,
        reference_format=p.reference_format,
        callback_url=p.request.callback_url,
        estimate={**p.estimate.as_dict(), "points": p.info.points, "parsed": p.info.parsed},
        max_attempts=settings.max_attempts,
    )


def send_all(session: Session, send: TaskSender, job_ids: list[str]) -> None:
    """Send each task; a failure leaves the job QUEUED for the reaper (the 202 still stands)."""
    for job_id in job_ids:
        try:
            send(job_id)
        except Exception:  # the broker is down: the reaper re-sends stale queued jobs
            log.exception("could not send task for job %s; the reaper will retry", job_id)
            continue
        jobs.mark_enqueued(session, job_id)
    session.commit()


def submit_job(
    session: Session,
    store: ArtifactStore,
    send: TaskSender,
    settings: Settings,
    *,
    tenant: str,
    request: JobRequest,
    scan: StagedFile,
    reference: StagedFile | None = None,
    idempotency_key: str | None = None,
) -> tuple[jobs.Job, bool]:
    """Accept one job; returns (job, created). Same Idempotency-Key and body -> the earlier job."""
    digest = request_hash(
        {
            "kind": "job",
            "request": request.__dict__,
            "scan": scan.sha256,
            "reference": reference.sha256 if reference else None,
        }
    )
    if idempotency_key:
        record = jobs.check_idempotency(session, tenant, idempotency_key, digest)
        if record is not None:
            return jobs.get_job(session, tenant, record.resource_id), False
    prepared = prepare(request, scan, reference, store, settings)
    _check_active(session, tenant, 1, settings)
    job = _insert(session, store, prepared, tenant, settings, None)
    try:
        if idempotency_key:  # the flush inside meets the unique constraint when a concurrent request won
            jobs.save_idempotency(session, tenant, idempotency_key, digest, "job", job.id)
        session.commit()
    except IntegrityError:  # a concurrent request with the same key won the race
        session.rollback()
        store.delete_prefix(f"inputs/{job.id}")
        record = jobs.check_idempotency(session, tenant, idempotency_key, digest)
        return jobs.get_job(session, tenant, record.resource_id), False
    send_all(session, send, [job.id])
    return job, True


def submit_batch(
    session: Session,
    store: ArtifactStore,
    send: TaskSender,
    settings: Settings,
    *,
    tenant: str,
    items: list[tuple[JobRequest, StagedFile]],
    meta: dict,
    idempotency_key: str | None = None,
) -> tuple[jobs.Batch, bool]:
    """Accept many jobs at once: all are checked before any is stored (one bad file refuses the batch)."""
    if not items:
        raise InvalidInput("a batch needs at least one scan", code="empty_batch")
    digest = request_hash(
        {"kind": "batch", "meta": meta, "items": [(r.__dict__, s.sha256) for r, s in items]}
    )
    if idempotency_key:
        record = jobs.check_idempotency(session, tenant, idempotency_key, digest)
        if record is not None:
            return jobs.get_batch(session, tenant, record.resource_id), False
    prepared = []
    for index, (request, scan) in enumerate(items):
        try:
            prepared.append(prepare(request, scan, None, store, settings))
        except InvalidInput as exc:
            exc.details = {**exc.details, "item": index, "filename": scan.filename}
            raise
    _check_active(session, tenant, len(items), settings)
    batch = jobs.create_batch(session, tenant, meta)
    created = [_insert(session, store, p, tenant, settings, batch.id) for p in prepared]
    try:
        if idempotency_key:
            jobs.save_idempotency(session, tenant, idempotency_key, digest, "batch", batch.id)
        session.commit()
    except IntegrityError:  # a concurrent request with the same key won the race: answer with its batch
        session.rollback()
        for job in created:
            store.delete_prefix(f"inputs/{job.id}")
        record = jobs.check_idempotency(session, tenant, idempotency_key, digest)
        return jobs.get_batch(session, tenant, record.resource_id), False
    send_all(session, send, [job.id for job in created])
    return batch, True
