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
import math
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from models.errors import InvalidInput
from models.export import EXPORTERS
from models.methods import GridOptions
from worker import jobs
from worker.artifacts import ArtifactStore, input_key
from worker.errors import ExceedsCapacity, RateLimited, ServerBusy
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

#: outputs written when the caller names none (and for a row stored without ``outputs``): small
#: and fast, no LOD, no USD
DEFAULT_OUTPUTS = ("glb", "ply", "metrics", "preview")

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
    """What the input check found: the scan's format and how many points it holds."""

    format: str
    points: int
    """points read (exact when parsed, estimated from the size otherwise)"""
    parsed: bool


@dataclass(frozen=True)
class Estimate:
    """Pre-flight estimate of one job's peak memory and run time on a worker."""

    memory_bytes: int
    seconds: float
    kept_points: int | None = None
    """points the reconstruction works on (after the crop/roi and the worker's cap); None when
    the input was not parsed and no region bounds it"""
    tiles: dict | None = None
    """the tile plan (``models.scene.tiling.TilePlan.to_dict``) when the job is tiled"""
    basis: str = "points and resolution"
    """what the estimate was made from (parsed points, a region's extent, or the size alone)"""

    def as_dict(self) -> dict:
        """The estimate as stored on the job and answered by ``/estimate``: seconds rounded, the tile plan
        reduced to its summary.
        """
        out: dict = {
            "memory_bytes": self.memory_bytes,
            "seconds": round(self.seconds, 1),
            "basis": self.basis,
        }
        if self.kept_points is not None:
            out["kept_points"] = self.kept_points
        if self.tiles is not None:
            out["tiles"] = {
                k: self.tiles[k]
                for k in (
                    "blocks",
                    "tiles",
                    "occupied_tiles",
                    "expected_queries",
                    "estimated_seconds",
                    "cell",
                )
            }
        return out


def request_hash(parts: dict) -> str:
    """Digest of a request (options + file digests) for Idempotency-Key comparison."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def _local(store: ArtifactStore, staged: StagedFile) -> Path:
    if staged.path is not None:
        return staged.path
    assert staged.key is not None, "a staged file is on local disk or in the store"
    return store.local_path(staged.key)


_PARSE_SLOTS: dict[int, threading.BoundedSemaphore] = {}
_PARSE_SLOTS_LOCK = threading.Lock()


@contextmanager
def parse_slot(settings: Settings) -> Iterator[None]:
    """One of this process's ``parse_check_concurrency`` slots for the checks before a 202 (full
    parse, reference mesh, scene pre-flight), held while the block runs; ``ServerBusy`` when none
    frees up within ``parse_check_wait_seconds``.
    """
    with _PARSE_SLOTS_LOCK:
        slots = _PARSE_SLOTS.setdefault(
            settings.parse_check_concurrency, threading.BoundedSemaphore(settings.parse_check_concurrency)
        )
    if not slots.acquire(timeout=settings.parse_check_wait_seconds):
        raise ServerBusy(
            f"{settings.parse_check_concurrency} uploads are being checked; send this one again shortly",
            retry_after=max(1, math.ceil(settings.parse_check_wait_seconds / 2)),
        )
    try:
        yield
    finally:
        slots.release()
        release_freed_memory()


def release_freed_memory() -> None:
    """Hand freed heap pages back to the OS (glibc ``malloc_trim``; nothing elsewhere). Each
    thread that parsed keeps its own malloc arena, so without this the API's resident memory grows
    with every thread that ever parsed a large scan, though only a few parse at once.
    """
    global _MALLOC_TRIM
    if _MALLOC_TRIM is None:
        import ctypes
        import ctypes.util

        name = ctypes.util.find_library("c")
        libc = ctypes.CDLL(name) if name else None
        _MALLOC_TRIM = getattr(libc, "malloc_trim", False) if libc is not None else False
    if _MALLOC_TRIM:
        _MALLOC_TRIM(0)


_MALLOC_TRIM: Any = None
"""glibc's ``malloc_trim`` once looked up, False where there is none"""


def inspect_input(path: Path, filename: str, size: int, settings: Settings) -> InputInfo:
    """Recognise the format from the head bytes, then parse small files fully (bad files fail before the 202)."""
    from models.io import detect_format, read_cloud

    with open(path, "rb") as fh:
        head = fh.read(HEAD_BYTES)
    fmt = detect_format(head, filename)
    if size > settings.parse_check_max_bytes:
        # a full parse of a multi-GB scan belongs to the worker; ~16 bytes per point is the densest encoding
        return InputInfo(format=fmt, points=max(1, size // 16), parsed=False)
    cloud = read_cloud(
        path, format=fmt, max_points=settings.max_points, max_decoded_bytes=settings.max_decoded_bytes
    )
    if len(cloud) == 0:
        raise InvalidInput("the file holds no points", code="no_points")
    from models.pipeline import ReconstructOptions
    from models.preprocess import validate_geometry

    # what the worker's pipeline would refuse (one point, a line, a plane) is refused before the 202
    validate_geometry(cloud.points, min_points=ReconstructOptions.min_points)
    return InputInfo(format=fmt, points=len(cloud), parsed=True)


def inspect_reference(path: Path, filename: str) -> str:
    """The format of a reference mesh, recognised from its head bytes and read once in full;
    ``InvalidInput`` ``unsupported_format`` when it is not a mesh format, the reader's error when it
    cannot be read.
    """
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


#: the assumed cost model (not fitted; docs/service.md): a process, bytes and microseconds per
#: point, per dense grid cell (untiled), per refined block node and per output face (tiled)
PROCESS_BYTES = 512 * 1024**2
BYTES_PER_POINT = 400
BYTES_PER_CELL = 12
BYTES_PER_BLOCK_NODE = 40
BYTES_PER_FACE = 120
BYTES_PER_TILE_POINT = 64
"""a tile provider's copy of its points and context (points, normals, kd-tree), per point"""
TILE_CONTEXT = 8
"""a tile sees its core's points times this (support and context: twice the core per axis)"""
FACES_PER_TILE_FACE = 4
"""output faces per tile_cells^2 of an occupied tile (a surface crossing it, with folds)"""
BASE_SECONDS = 20.0
SECONDS_PER_POINT = 4e-5
SECONDS_PER_CELL = 2e-7


def _region_points(cloud, crop, roi) -> tuple[object, int]:
    from models.scene.region import apply_region

    kept, report = apply_region(cloud, crop, roi)  # InvalidInput(empty_region) when nothing is left
    return kept, int(report["kept_points"])


def _region_extent(crop, roi) -> tuple[np.ndarray, np.ndarray] | None:
    """Axis-aligned bounds of the crop and roi (their intersection when both are given)."""
    bounds = []
    if crop is not None:
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        world = np.asarray(crop.center) + (corners * np.asarray(crop.half_size)) @ np.asarray(crop.rotation).T
        bounds.append((world.min(axis=0), world.max(axis=0)))
    if roi is not None:
        c = np.asarray(roi.center)
        bounds.append((c - roi.radius, c + roi.radius))
    if not bounds:
        return None
    lo = np.max([b[0] for b in bounds], axis=0)
    hi = np.min([b[1] for b in bounds], axis=0)
    return lo, np.maximum(hi, lo)


def estimate_job(
    points: int,
    resolution: int,
    settings: Settings,
    *,
    method: str | None = None,
    options: dict | None = None,
    cloud=None,
) -> Estimate:
    """A deliberately conservative model (assumed, not fitted; see docs/service.md).

    Untiled: memory = 0.5 GB process + 400 B per point (cloud, kd-tree, normals, copies)
    + 12 B per grid cell (float32 occupancy, marching-cubes workspace); seconds = 20 s + 40 us per
    point + 0.2 us per grid cell.

    The scene options in ``options`` change it: a crop/roi counts only the points inside it (exact
    when ``cloud``, the parsed input, is given; otherwise at most every point, inside the region's
    extent), and a job the pipeline would tile (``models.scene.tiling``: ``tiling=on``, or
    ``auto`` with a ``detail`` finer than one pass) replaces the dense grid by the tile plan's
    bounded working set: one block's nodes, three slabs of tile providers (each its measured bytes
    plus its points and context), and the output mesh (4 faces per tile_cells^2 of every occupied
    tile); its seconds are the plan's (the provider's
    measured build time and query rate, ``models.scene.providers``).
    """
    from models.scene.options import scene_options_from
    from models.scene.providers import BUILD_SECONDS, OCCUPANCY_PROVIDERS, PROVIDER_BYTES, QUERIES_PER_SECOND
    from models.scene.tiling import plan_extent, plan_tiles

    scene = scene_options_from(options or {})
    crop, roi, tiling = scene["crop"], scene["roi"], scene["tiling"]
    kept = min(points, settings.max_points)
    known: np.ndarray | None = None  # the points the reconstruction sees, when parsed
    extent = None
    basis = "points and resolution"
    if cloud is not None:
        if crop is not None or roi is not None:
            cloud, kept = _region_points(cloud, crop, roi)
            basis = "parsed points inside the crop/roi"
        known = np.asarray(cloud.points)
    elif crop is not None or roi is not None:
        extent = _region_extent(crop, roi)
        basis = "the crop/roi extent (input not parsed: every point assumed inside)"
    kept = min(kept, settings.max_points)

    plan = None
    if (
        method is not None
        and method in OCCUPANCY_PROVIDERS
        and tiling.mode != "off"
        and (known is not None or extent is not None)
    ):
        rate = QUERIES_PER_SECOND.get(method)
        build = BUILD_SECONDS.get(method, 0.0)
        if known is not None:
            plan = plan_tiles(known, resolution, tiling, queries_per_second=rate, build_seconds=build)
        else:
            assert extent is not None  # the condition above: the points or the region's extent
            plan = plan_extent(
                extent[0], extent[1], resolution, tiling, queries_per_second=rate, build_seconds=build
            )
        if plan.tiles > tiling.max_tiles:
            # the worker would refuse the same plan (models.scene.providers.run_maybe_tiled)
            raise InvalidInput(
                f"tiling would need {plan.tiles} tiles (limit {tiling.max_tiles}): coarsen the detail",
                code="too_large",
                details={"plan": plan.to_dict()},
            )
        if plan.tiled and plan.occupied_tiles == 0:
            # every tile would be dropped for holding too few points: the worker would fail late
            raise InvalidInput(
                f"no {plan.cell * tiling.tile_cells:.4g}-unit tile would hold {tiling.min_tile_points} points: "
                "the detail is finer than the scan's point spacing (coarsen the detail or the resolution)",
                code="invalid_option",
                details={"field": "detail", "plan": plan.to_dict()},
            )
        if not plan.tiled:
            plan = None
    elif method in OCCUPANCY_PROVIDERS and tiling.mode == "on":
        basis = "points and resolution (tiled, extent unknown until the worker reads the scan)"

    base = PROCESS_BYTES + BYTES_PER_POINT * kept
    if plan is None:
        cells = resolution**3
        memory = int(base + BYTES_PER_CELL * cells)
        seconds = BASE_SECONDS + SECONDS_PER_POINT * kept + SECONDS_PER_CELL * cells
        return Estimate(memory_bytes=memory, seconds=seconds, kept_points=kept, basis=basis)
    assert method is not None  # a tile plan is made only for an occupancy provider
    b = tiling.tile_cells
    block_nodes = (b + 4 * 2 * 2 + 1) ** 3  # a haloed block at full resolution (HALO 2, 4x refinement)
    slab = math.ceil(plan.occupied_tiles / max(plan.blocks))
    tile_points = TILE_CONTEXT * kept / plan.occupied_tiles
    provider_bytes = PROVIDER_BYTES.get(method, 0) + BYTES_PER_TILE_POINT * tile_points
    faces = plan.occupied_tiles * FACES_PER_TILE_FACE * b * b
    memory = int(
        base + BYTES_PER_BLOCK_NODE * block_nodes + 3 * slab * provider_bytes + BYTES_PER_FACE * faces
    )
    tile_seconds = (
        plan.estimated_seconds if plan.estimated_seconds is not None else SECONDS_PER_CELL * plan.max_queries
    )
    seconds = BASE_SECONDS + SECONDS_PER_POINT * kept + tile_seconds
    return Estimate(memory_bytes=memory, seconds=seconds, kept_points=kept, tiles=plan.to_dict(), basis=basis)


def _read_for_preflight(path: Path, input_format: str | None, settings: Settings):
    from models.io import read_cloud

    return read_cloud(
        path,
        format=input_format,
        max_points=settings.max_points,
        max_decoded_bytes=settings.max_decoded_bytes,
    )


def preflight(
    points: int,
    resolution: int,
    settings: Settings,
    *,
    method: str | None = None,
    options: dict | None = None,
    scan: Path | None = None,
    input_format: str | None = None,
) -> Estimate:
    """Refuse a job that cannot fit a worker, instead of letting it die out of memory.

    With scene options (crop, roi, tiling) and a parsed input (``scan``, read again here only
    then), the estimate counts the region's points and uses the tile plan: a job too big for one
    pass can fit thanks to tiling, a crop that keeps nothing is ``InvalidInput(empty_region)``
    and a plan over ``max_tiles`` is ``InvalidInput(too_large)``, all before anything is stored.
    """
    from models.scene.options import SCENE_DEFAULTS

    values = options or {}
    scene_set = any(values.get(k) is not None for k in ("crop", "crop_box", "roi", "detail")) or values.get(
        "tiling"
    ) not in (None, SCENE_DEFAULTS["tiling"])
    cloud = _read_for_preflight(scan, input_format, settings) if (scene_set and scan is not None) else None
    estimate = estimate_job(points, resolution, settings, method=method, options=values, cloud=cloud)
    limits = {"memory_bytes": settings.worker_memory_bytes, "seconds": settings.task_time_limit}
    if estimate.memory_bytes > limits["memory_bytes"] or estimate.seconds > limits["seconds"]:
        advice = (
            "coarsen the detail or crop the scan"
            if estimate.tiles is not None
            else "lower the resolution or max_points, crop the scan, or tile it (tiling=on with implicit-hoppe "
            "or c2r3d-nocomplete)"
        )
        raise ExceedsCapacity(
            f"the job needs about {estimate.memory_bytes / 1024**3:.1f} GiB and {estimate.seconds:.0f} s; "
            f"a worker has {limits['memory_bytes'] / 1024**3:.1f} GiB and {limits['seconds']} s ({advice})",
            details={"estimate": estimate.as_dict(), "limits": limits},
        )
    return estimate


def check_method(name: str) -> None:
    """``UnknownComponent`` (listing the valid names) unless ``name`` is a registered method."""
    from models.pipeline import get_method

    get_method(name)


def check_restart(job: jobs.Job, request: JobRequest, store: ArtifactStore, settings: Settings) -> None:
    """The checks of ``prepare`` that a restart's new options can fail: the method, the outputs
    and the pre-flight estimate, made as at submission (the points counted then, and the stored
    input read again for a region or tiling when it was parsed then).
    """
    check_method(request.method)
    unknown = set(request.options.get("outputs", [])) - set(OUTPUTS)
    if unknown:
        raise InvalidInput(
            f"unknown outputs {sorted(unknown)}; valid: {sorted(OUTPUTS)}", code="invalid_option"
        )
    estimate = job.estimate or {}
    preflight(
        int(estimate.get("points") or max(1, job.input_bytes // 16)),
        int(request.options.get("resolution", GridOptions.resolution)),
        settings,
        method=request.method,
        options=request.options,
        scan=store.local_path(job.input_key) if estimate.get("parsed") else None,
        input_format=job.input_format,
    )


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
        if not settings.webhook_secret:
            raise InvalidInput(
                "this deployment sends no webhooks: C2R3D_WEBHOOK_SECRET is not set (poll "
                "GET /jobs/{id} instead, or ask the operator to set the secret)",
                code="webhooks_not_configured",
            )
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
    # the decoding below holds whole clouds and meshes: a bounded number run at once
    with parse_slot(settings):
        info = inspect_input(_local(store, scan), scan.filename, scan.size, settings)
        ref_format = inspect_reference(_local(store, reference), reference.filename) if reference else None
        resolution = int(request.options.get("resolution", GridOptions.resolution))
        estimate = preflight(
            info.points,
            resolution,
            settings,
            method=request.method,
            options=request.options,
            scan=_local(store, scan) if info.parsed else None,
            input_format=info.format,
        )
    return _Prepared(request, scan, info, reference, ref_format, estimate)


def _store(store: ArtifactStore, key_prefix_job: str, staged: StagedFile) -> str:
    if staged.key is not None:
        return staged.key
    assert staged.path is not None, "a staged file is on local disk or in the store"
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
        record = jobs.check_idempotency(session, tenant, idempotency_key, digest) if idempotency_key else None
        if record is None:  # not a lost race on the key: the constraint failure is the error
            raise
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
        record = jobs.check_idempotency(session, tenant, idempotency_key, digest) if idempotency_key else None
        if record is None:  # not a lost race on the key: the constraint failure is the error
            raise
        return jobs.get_batch(session, tenant, record.resource_id), False
    send_all(session, send, [job.id for job in created])
    return batch, True
