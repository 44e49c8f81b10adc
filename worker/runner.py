"""Run one job: claim its lease, reconstruct with progress into the row, write and publish artifacts.

``run_job`` is what the Celery task calls and what unit tests call directly. The lease decides
everything: no lease, no work; a lost lease (expired and re-claimed elsewhere, job deleted)
means this attempt's outputs are discarded, never published. A forked heartbeat process renews the
lease while the pipeline computes; the progress callback raises at the next stage boundary
when the job was cancelled or the lease lost. Failures are recorded on the row as a typed
``error_code`` + message; nothing is returned to the broker (``ignore_result``).
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
import tempfile
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np

from models.errors import C2R3DError
from models.io import read_cloud, read_mesh
from models.pipeline import ReconstructionResult, ReconstructOptions
from models.reconstruct import reconstruct as pipeline_reconstruct
from models.scene.options import SCENE_DEFAULTS, scene_options_from
from models.scene.region import apply_region
from worker import jobs, stages
from worker.artifacts import ArtifactStore, attempt_prefix, job_prefix
from worker.db import session_scope
from worker.errors import STORAGE_ERRNOS, JobCancelled, LeaseLost
from worker.lease import Lease
from worker.outputs import jsonable, publish, published_prefix, write_outputs
from worker.settings import Settings

log = logging.getLogger(__name__)

ReconstructFn = Callable[..., ReconstructionResult]
"""``models.reconstruct.reconstruct(cloud, options, progress) -> ReconstructionResult``"""

#: exception type name -> error code for failures that are not C2R3DErrors
CODE_BY_EXCEPTION = {
    "SoftTimeLimitExceeded": "time_limit_exceeded",
    "TimeLimitExceeded": "time_limit_exceeded",
    "MemoryError": "out_of_memory",
}


def _options_for(job: jobs.Job, reference, settings: Settings):
    """The job's stored options as ``models.pipeline.ReconstructOptions`` (unknown keys ignored).

    The scene options (``crop``, ``roi``, ``mode``, ... as stored by ``service.schemas``) go
    through ``models.scene.options.scene_options_from``, the CLI's own mapping, to ``crop``,
    ``roi``, ``scene``, ``tiling``; a row without them gets the defaults.
    """
    names = {f.name for f in dataclasses.fields(ReconstructOptions)}
    values = {k: v for k, v in job.options.items() if k in names and k not in SCENE_DEFAULTS}
    values.update(scene_options_from(job.options))
    values["method"] = job.method
    if "device" in names:
        values["device"] = settings.device
    if "reference" in names and reference is not None:
        values["reference"] = reference
    if values.get("max_points"):  # the caller may lower the pipeline's default, never exceed the worker's cap
        values["max_points"] = min(int(values["max_points"]), settings.max_points)
    return ReconstructOptions(**values)


def _finish(url: str, job_id: str, owner: str, status: str, **values) -> bool:
    try:
        with session_scope(url) as session:
            jobs.finish_job(session, job_id, owner, status, **values)
        return True
    except LeaseLost:
        log.warning("job %s: lease lost before %s could be recorded; attempt discarded", job_id, status)
        return False


class _Stages:
    """The worker's stages of one attempt (``worker.stages``): reuse a verified checkpoint of an
    earlier attempt, or run the stage, keep its output and record it under the lease.
    """

    def __init__(self, job: jobs.Job, owner: str, store: ArtifactStore, settings: Settings, attempt: str):
        self.job, self.owner, self.store, self.settings, self.attempt = job, owner, store, settings, attempt
        self.records: dict = dict(job.checkpoints or {})
        self.resumed: list[str] = []

    def reuse(self, stage: str, fp: str) -> dict | None:
        record = stages.verified(self.store, self.records.get(stage), fp)
        if record is None:
            self.records.pop(stage, None)  # stale or damaged: later stages cannot build on it either
            for later in stages.STAGES[stages.STAGES.index(stage) + 1 :]:
                self.records.pop(later, None)
        else:  # this stage and the ones it was built from are skipped
            skipped = stages.STAGES[: stages.STAGES.index(stage) + 1]
            self.resumed = [s for s in stages.STAGES if s in skipped or s in self.resumed]
        return record

    def record(self, stage: str, record: dict) -> None:
        self.records[stage] = record
        with session_scope(self.settings.resolved_database_url) as session:
            jobs.record_checkpoints(session, self.job.id, self.owner, self.records)

    def keep(self, stage: str, name: str, data: bytes, fp: str, extra: dict | None = None) -> None:
        key = f"{stages.stage_prefix(self.attempt, stage)}/{name}"
        self.record(stage, stages.checkpoint(fp, {name: stages.save(self.store, key, data)}, extra))

    def path_of(self, record: dict, name: str) -> Path:
        return self.store.local_path(record["objects"][name]["key"])


def _load(job: jobs.Job, run: _Stages, settings: Settings, store: ArtifactStore, fp: str):
    """The ``load`` stage: the scan as the reconstruction will see it.

    With a crop/roi the region is applied here, right after reading and before the point cap, as
    the CLI does: the reader keeps up to ``region_read_max_points`` (the whole scan, for most), the
    region is cut from those, and only then are the points inside capped at ``max_points``. A crop
    of a dense scan so keeps the scan's density, while what later stages (and the checkpoint) hold
    is bounded by ``max_points``. Without a region the reader caps at ``max_points`` itself.
    """
    record = run.reuse("load", fp)
    if record is not None:
        return stages.decode_cloud(run.path_of(record, "cloud.npz"))
    started = time.perf_counter()
    scene = scene_options_from(job.options)
    crop, roi = scene["crop"], scene["roi"]
    region = crop is not None or roi is not None
    seed = int(job.options.get("seed") or 0)
    cloud = read_cloud(
        store.local_path(job.input_key),
        format=job.input_format,
        max_points=max(settings.region_read_max_points, settings.max_points)
        if region
        else settings.max_points,
        units=job.options.get("units"),
        seed=seed,
        max_decoded_bytes=settings.max_decoded_bytes,
    )
    if region:
        cloud = _region_then_cap(cloud, crop, roi, settings.max_points, seed)
    if time.perf_counter() - started >= settings.stage_cache_min_seconds:
        run.keep("load", "cloud.npz", stages.encode_cloud(cloud), fp)
    return cloud


def _region_then_cap(cloud, crop, roi, cap: int, seed: int):
    """The points of ``cloud`` inside ``crop``/``roi`` (``InvalidInput(empty_region)`` if none),
    at most ``cap`` of them (a seeded uniform choice, as the pipeline subsamples); ``meta["worker_region"]``
    says how many were read, inside and kept.
    """
    read = {
        "rows_read": cloud.meta.get("rows_read"),
        "read_subsampled_from": cloud.meta.get("subsampled_from"),
    }
    cloud, report = apply_region(cloud, crop, roi)
    inside = int(report["kept_points"])
    if inside > cap:
        cloud = cloud.select(np.sort(np.random.default_rng(seed).choice(inside, cap, replace=False)))
    counts = {**read, "points_read": report["input_points"], "inside": inside, "kept": len(cloud)}
    return dataclasses.replace(cloud, meta={**cloud.meta, "worker_region": counts})


def run_job(
    job_id: str,
    *,
    settings: Settings,
    store: ArtifactStore,
    reconstruct: ReconstructFn = pipeline_reconstruct,
    send_webhook: Callable[[str], None] | None = None,
    owner: str | None = None,
) -> str | None:
    """Execute one delivery of ``job_id``; returns the terminal status it recorded, or None if it did nothing.

    Stages (``worker.stages``): load -> reconstruct -> write -> publish; a stage an earlier
    attempt of this run completed (recorded on the row, outputs verified) is not run again.
    """
    owner = owner or uuid.uuid4().hex
    url = settings.resolved_database_url
    with session_scope(url) as session:
        job = jobs.claim_job(session, job_id, owner, settings.lease_seconds)
    if job is None:
        log.info("job %s: not claimable (done, cancelled, leased elsewhere or gone); skipping", job_id)
        return None
    prefix = attempt_prefix(job_id, job.attempts, owner)
    run = _Stages(job, owner, store, settings, prefix)
    lease = Lease(job_id, owner, settings)
    lease.start()
    scratch = Path(tempfile.mkdtemp(prefix=f"c2r3d-{job_id[:8]}-", dir=_scratch_root(settings)))
    status: str | None = None
    started = time.perf_counter()
    try:
        lease("load", 0.0)
        load_fp = stages.fingerprint(
            "load",
            job.input_key,
            job.input_sha256,
            job.options.get("units"),
            job.options.get("seed"),
            settings.max_points,
            settings.region_read_max_points,
            {k: job.options.get(k) for k in ("crop", "crop_box", "roi")},
        )
        reconstruct_fp = stages.fingerprint(
            "reconstruct", load_fp, job.method, job.options, job.reference_key, settings.device
        )
        write_fp = stages.fingerprint("write", reconstruct_fp)
        write = run.reuse("write", write_fp)
        if write is None:
            done = run.reuse("reconstruct", reconstruct_fp)
            if done is not None:
                result = stages.decode_result(run.path_of(done, "result.npz"))
                lease("metrics", 1.0)
            else:
                cloud = _load(job, run, settings, store, load_fp)
                reference = None
                if job.reference_key:
                    reference = read_mesh(store.local_path(job.reference_key), format=job.reference_format)
                lease("load", 1.0)
                reconstruct_started = time.perf_counter()
                result = reconstruct(cloud, _options_for(job, reference, settings), lease)
                lease.check()
                if "worker_region" in cloud.meta:
                    # the pipeline's own region report counts what it was given, the region already
                    result.metrics["worker_region"] = cloud.meta["worker_region"]
                if time.perf_counter() - reconstruct_started >= settings.stage_cache_min_seconds:
                    run.keep("reconstruct", "result.npz", stages.encode_result(result), reconstruct_fp)
            lease("write", 0.0)
            write_prefix = stages.stage_prefix(prefix, "write")
            outputs = write_outputs(job, result, store, write_prefix, scratch)
            lease.check()
            written = stages.checkpoint(write_fp, outputs["artifacts"], {"prefix": write_prefix, **outputs})
            run.record("write", written)
            write = written
        lease("write", 0.5)
        artifacts = publish(job_id, store, write)
        lease.check()
        timings = {**write["data"]["timings"], "job_total": round(time.perf_counter() - started, 3)}
        if run.resumed:
            timings["resumed_stages"] = run.resumed
        status = jobs.SUCCEEDED
        ok = _finish(
            url,
            job_id,
            owner,
            status,
            stage="done",
            progress=1.0,
            artifacts=artifacts,
            metrics=write["data"]["metrics"],
            timings=timings,
        )
    except JobCancelled:
        status = jobs.CANCELLED
        ok = _finish(
            url,
            job_id,
            owner,
            status,
            stage="cancelled",
            error_code="cancelled",
            error_message=f"cancelled by the client during stage {lease.stage!r}",
        )
    except LeaseLost:
        ok = False
    except C2R3DError as exc:
        status = jobs.FAILED
        ok = _finish(
            url,
            job_id,
            owner,
            status,
            stage="failed",
            error_code=exc.code,
            error_message=exc.message,
            error_details=jsonable(exc.details),
        )
    except Exception as exc:  # every failure ends on the row, typed; the traceback goes to the log
        status = jobs.FAILED
        if isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS:
            # a full or read-only disk is the deployment's, not the job's: the job waits for space
            log.error("job %s: storage refused a write in stage %s: %s", job_id, lease.stage, exc)
            with session_scope(url) as session:
                released = jobs.release_for_retry(
                    session,
                    job_id,
                    owner,
                    reason=f"the worker's storage refused a write in stage {lease.stage!r} ({exc.strerror})",
                    error_code="insufficient_storage",
                )
            ok = released == jobs.FAILED  # queued again (or the lease lost): this attempt has no result
        else:
            log.exception("job %s failed in stage %s", job_id, lease.stage)
            code = CODE_BY_EXCEPTION.get(type(exc).__name__, "internal_error")
            ok = _finish(
                url,
                job_id,
                owner,
                status,
                stage="failed",
                error_code=code,
                error_message=f"{type(exc).__name__}: {exc}"[:2000],
                error_details={"stage": lease.stage},
            )
    finally:
        lease.stop()
        shutil.rmtree(scratch, ignore_errors=True)
    if not ok:  # this attempt lost its lease for good: its files go unless the row's checkpoints use them
        remove_abandoned_attempts(job_id, store, settings)
        return None
    _clean_up(
        job_id,
        store,
        settings,
        keep=published_prefix(job_id, write["data"]["prefix"])
        if write and status == jobs.SUCCEEDED
        else None,
    )
    if job.callback_url and send_webhook is not None:
        try:
            send_webhook(job_id)
        except Exception:  # a webhook never decides a job's fate
            log.exception("job %s: could not queue its webhook", job_id)
    return status


def remove_abandoned_attempts(job_id: str, store: ArtifactStore, settings: Settings) -> list[str]:
    """Delete the attempt directories of ``job_id`` that no attempt can use any more
    (``stages.attempts_in_use``: neither the live lease holder's nor named by the row's
    checkpoints; all of them once the job has ended; everything under the job's prefix, published
    sets included, once its row is gone); returns the deleted attempt prefixes.

    The store is listed before the row is read: a directory in the listing belongs to an attempt
    that claimed the job before the read, so the read names it if it still holds the lease (an
    attempt claiming after the read has no directory in the listing). Never raises: what a failed
    pass leaves, the next one (the job's end, the next reaper pass) takes.
    """
    try:
        present = {stages.attempt_of(key) for key in store.list(f"{job_prefix(job_id)}/attempts")}
        with session_scope(settings.resolved_database_url) as session:
            job = jobs.find_job(session, job_id)
            in_use = set() if job is None else stages.attempts_in_use(job)
        if job is None:
            # deleted while this attempt ran: what it wrote after the DELETE removed the job's
            # files (a published set, attempt folders) belongs to nothing
            store.delete_prefix(job_prefix(job_id))
            return sorted(present)
        if not present:
            return []
        abandoned = sorted(present - in_use)
        for prefix in abandoned:
            store.delete_prefix(prefix)
    except Exception:
        log.exception("job %s: could not remove its abandoned attempts", job_id)
        return []
    if abandoned:
        log.info("job %s: removed abandoned attempts %s", job_id, abandoned)
    return abandoned


def _clean_up(job_id: str, store: ArtifactStore, settings: Settings, keep: str | None) -> None:
    """After the job's terminal state is recorded: every attempt's files (those of a run a restart
    began meanwhile excepted) and every published set but ``keep`` (earlier runs' artifacts, no
    longer on the row) are deleted.
    """
    remove_abandoned_attempts(job_id, store, settings)
    published = f"{job_prefix(job_id)}/published/"
    for name in {key[len(published) :].split("/", 1)[0] for key in store.list(published.rstrip("/"))}:
        if f"{published}{name}" != keep:
            store.delete_prefix(f"{published}{name}")


def _scratch_root(settings: Settings) -> Path:
    root = settings.data_dir.resolve() / "scratch"
    root.mkdir(parents=True, exist_ok=True)
    return root
