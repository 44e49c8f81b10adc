"""The job store: tables, the job state machine, leases, idempotency records, batches and uploads.

The job row is the truth. The broker may deliver a task twice or lose it; what a worker may do is
decided here by conditional UPDATEs (``... WHERE status = 'queued' ...``) whose row count says who
won, so the same code is atomic on SQLite and PostgreSQL without explicit locks.

State machine (``TRANSITIONS``)::

    queued  -> running | cancelled | failed
    running -> succeeded | failed | cancelled | queued (reaper, lease expired, attempts left)
    succeeded | failed | cancelled -> queued (restart)

Times are UNIX epoch seconds (float) so comparisons are portable between databases.
"""

from __future__ import annotations

import base64
import time
import uuid
from dataclasses import dataclass
from typing import Any, cast

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    Float,
    Integer,
    String,
    Text,
    UniqueConstraint,
    case,
    delete,
    func,
    select,
    update,
)
from sqlalchemy.engine import CursorResult
from sqlalchemy.orm import Mapped, Session, mapped_column
from sqlalchemy.sql.expression import Executable

from worker.errors import (
    BatchNotFound,
    IdempotencyConflict,
    JobNotFound,
    JobStateConflict,
    LeaseLost,
    UploadNotFound,
)
from worker.latency import record_duration
from worker.tables import Base

QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELLED = "queued", "running", "succeeded", "failed", "cancelled"
TERMINAL = frozenset({SUCCEEDED, FAILED, CANCELLED})
ACTIVE = frozenset({QUEUED, RUNNING})
STATUSES = (QUEUED, RUNNING, SUCCEEDED, FAILED, CANCELLED)

TRANSITIONS: dict[str, frozenset[str]] = {
    QUEUED: frozenset({RUNNING, CANCELLED, FAILED}),
    RUNNING: frozenset({SUCCEEDED, FAILED, CANCELLED, QUEUED}),
    SUCCEEDED: frozenset({QUEUED}),
    FAILED: frozenset({QUEUED}),
    CANCELLED: frozenset({QUEUED}),
}


def sources_of(target: str) -> frozenset[str]:
    """States from which ``target`` may be entered."""
    return frozenset(s for s, targets in TRANSITIONS.items() if target in targets)


def new_id() -> str:
    """A fresh random id for a job, batch or upload (32 hex digits)."""
    return uuid.uuid4().hex


def _age(job_id: str, now: float):
    """SQL: seconds from the job's submission to ``now`` (for its duration, in the same statement)."""
    return now - select(Job.created_at).where(Job.id == job_id).scalar_subquery()


def guarded_write(session: Session, statement: Executable) -> CursorResult[Any]:
    """The result of an UPDATE or DELETE, whose ``rowcount`` says whether its guard matched: the
    session returns a ``CursorResult`` for such a statement, though its signature says ``Result``.
    """
    return cast("CursorResult[Any]", session.execute(statement))


class Job(Base):
    """One reconstruction request and everything known about its execution."""

    __tablename__ = "c2r3d_jobs"
    __table_args__ = (UniqueConstraint("id"),)

    seq: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    id: Mapped[str] = mapped_column(String(32), index=True)
    tenant: Mapped[str] = mapped_column(String(64), index=True)
    batch_id: Mapped[str | None] = mapped_column(String(32), index=True, default=None)
    status: Mapped[str] = mapped_column(String(16), index=True, default=QUEUED)
    stage: Mapped[str] = mapped_column(String(32), default="queued")
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    method: Mapped[str] = mapped_column(String(64))
    options: Mapped[dict] = mapped_column(JSON, default=dict)
    meta: Mapped[dict] = mapped_column("metadata", JSON, default=dict)
    input_key: Mapped[str] = mapped_column(String(256))
    input_name: Mapped[str] = mapped_column(String(256), default="")
    input_format: Mapped[str] = mapped_column(String(16))
    input_bytes: Mapped[int] = mapped_column(BigInteger, default=0)
    input_sha256: Mapped[str] = mapped_column(String(64), default="")
    reference_key: Mapped[str | None] = mapped_column(String(256), default=None)
    reference_format: Mapped[str | None] = mapped_column(String(16), default=None)
    callback_url: Mapped[str | None] = mapped_column(Text, default=None)
    estimate: Mapped[dict] = mapped_column(JSON, default=dict)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    lease_owner: Mapped[str | None] = mapped_column(String(64), default=None)
    lease_expires_at: Mapped[float | None] = mapped_column(Float, default=None)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    error_code: Mapped[str | None] = mapped_column(String(64), default=None)
    error_message: Mapped[str | None] = mapped_column(Text, default=None)
    error_details: Mapped[dict] = mapped_column(JSON, default=dict)
    timings: Mapped[dict] = mapped_column(JSON, default=dict)
    metrics: Mapped[dict] = mapped_column(JSON, default=dict)
    artifacts: Mapped[dict] = mapped_column(JSON, default=dict)
    """name -> {"key", "size", "sha256", "media_type"} of the published attempt"""
    checkpoints: Mapped[dict] = mapped_column(JSON, default=dict, server_default="{}")
    """stage -> {"fingerprint", "objects": {name: {"key", "size", "sha256"}}, "data"} of the stages
    this run has completed (``worker.stages``): a retried attempt resumes after them; cleared by restart"""
    webhook_status: Mapped[str | None] = mapped_column(String(16), default=None)
    webhook_attempts: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    enqueued_at: Mapped[float | None] = mapped_column(Float, default=None)
    """when the job's task was last handed to the broker (None: never, or the last send failed)"""
    resends: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    """the reaper's lost-message re-sends since the task was last sent by the API or a requeue: each
    doubles the wait before the next (``resend_window``)"""
    started_at: Mapped[float | None] = mapped_column(Float, default=None)
    finished_at: Mapped[float | None] = mapped_column(Float, default=None)
    updated_at: Mapped[float] = mapped_column(Float, default=time.time)


class Batch(Base):
    """A group of jobs submitted together (``POST /batches``); its jobs carry its id."""

    __tablename__ = "c2r3d_batches"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    tenant: Mapped[str] = mapped_column(String(64), index=True)
    meta: Mapped[dict] = mapped_column("metadata", JSON, default=dict)
    created_at: Mapped[float] = mapped_column(Float, default=time.time)


class Upload(Base):
    """A resumable upload: parts arrive one by one, commit assembles them into one stored file."""

    __tablename__ = "c2r3d_uploads"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    tenant: Mapped[str] = mapped_column(String(64), index=True)
    filename: Mapped[str] = mapped_column(String(256))
    size: Mapped[int] = mapped_column(BigInteger)
    """declared total size in bytes"""
    status: Mapped[str] = mapped_column(String(16), default="open")
    """open | committed"""
    key: Mapped[str | None] = mapped_column(String(256), default=None)
    """artifact-store key of the assembled file once committed"""
    sha256: Mapped[str | None] = mapped_column(String(64), default=None)
    created_at: Mapped[float] = mapped_column(Float, default=time.time)


class IdempotencyRecord(Base):
    """The job or batch an Idempotency-Key created, with the digest of the request that created it: the
    same key with the same request answers with that resource, with another request it is a conflict.
    Unique per tenant and key, so of two concurrent requests with one key only one inserts.
    """

    __tablename__ = "c2r3d_idempotency"
    __table_args__ = (UniqueConstraint("tenant", "key"),)

    seq: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    tenant: Mapped[str] = mapped_column(String(64))
    key: Mapped[str] = mapped_column(String(256))
    request_hash: Mapped[str] = mapped_column(String(64))
    kind: Mapped[str] = mapped_column(String(16))
    """job | batch"""
    resource_id: Mapped[str] = mapped_column(String(32))
    created_at: Mapped[float] = mapped_column(Float, default=time.time)


# --------------------------------------------------------------------------- reads


def storable(text: str) -> bool:
    """Whether the job store can hold or look up ``text``: PostgreSQL's text refuses NUL, and no
    id the store generated has one.
    """
    return "\x00" not in text


def get_job(session: Session, tenant: str | None, job_id: str) -> Job:
    """The job, if it exists and belongs to ``tenant`` (None: any tenant; workers only)."""
    if not storable(job_id):
        raise JobNotFound(job_id)
    query = select(Job).where(Job.id == job_id)
    if tenant is not None:
        query = query.where(Job.tenant == tenant)
    job = session.scalars(query).first()
    if job is None:
        raise JobNotFound(job_id)
    return job


def find_job(session: Session, job_id: str) -> Job | None:
    """The job ``job_id`` of any tenant, or None when there is none (a worker's lookup)."""
    return session.scalars(select(Job).where(Job.id == job_id)).first()


def encode_cursor(seq: int) -> str:
    """The opaque page cursor of a job sequence number (URL-safe base64, unpadded)."""
    return base64.urlsafe_b64encode(str(seq).encode()).decode().rstrip("=")


def decode_cursor(cursor: str) -> int:
    """The job sequence number of a page cursor; ``InvalidInput`` ``invalid_cursor`` for one this store
    did not hand out.
    """
    from models.errors import InvalidInput

    try:
        seq = int(base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode())
    except (ValueError, UnicodeDecodeError) as exc:
        raise InvalidInput("malformed cursor", code="invalid_cursor") from exc
    # a cursor is a job sequence number: anything outside a BIGINT is not one of ours (and would
    # overflow the database's integer comparison)
    if not 0 < seq < 2**63:
        raise InvalidInput("malformed cursor", code="invalid_cursor")
    return seq


def list_jobs(
    session: Session,
    tenant: str,
    *,
    status: str | None = None,
    batch_id: str | None = None,
    meta: dict[str, str] | None = None,
    limit: int = 50,
    cursor: str | None = None,
) -> tuple[list[Job], str | None]:
    """Newest first; ``meta`` matches string values of the job's metadata; returns (page, next cursor)."""
    query = select(Job).where(Job.tenant == tenant)
    if status is not None:
        query = query.where(Job.status == status)
    if batch_id is not None:
        query = query.where(Job.batch_id == batch_id)
    for key, value in (meta or {}).items():
        query = query.where(Job.meta[key].as_string() == value)
    if cursor is not None:
        query = query.where(Job.seq < decode_cursor(cursor))
    rows = list(session.scalars(query.order_by(Job.seq.desc()).limit(limit + 1)))
    next_cursor = encode_cursor(rows[limit - 1].seq) if len(rows) > limit else None
    return rows[:limit], next_cursor


def counts_by_status(session: Session, *, tenant: str | None = None, batch_id: str | None = None) -> dict:
    """Jobs per status (every status present, zero when none), optionally of one tenant or one batch."""
    query = select(Job.status, func.count()).group_by(Job.status)
    if tenant is not None:
        query = query.where(Job.tenant == tenant)
    if batch_id is not None:
        query = query.where(Job.batch_id == batch_id)
    counts = dict.fromkeys(STATUSES, 0)
    counts.update({status: n for status, n in session.execute(query)})
    return counts


def active_jobs(session: Session, tenant: str) -> int:
    """How many of ``tenant``'s jobs are queued or running."""
    query = select(func.count()).where(Job.tenant == tenant, Job.status.in_(ACTIVE))
    return int(session.scalar(query) or 0)


# --------------------------------------------------------------------------- writes by the API


def create_job(session: Session, **fields) -> Job:
    """Insert a QUEUED job (the caller has already stored its input durably)."""
    now = time.time()
    job = Job(id=fields.pop("id", None) or new_id(), status=QUEUED, created_at=now, updated_at=now, **fields)
    session.add(job)
    session.flush()
    return job


def mark_enqueued(session: Session, job_id: str) -> None:
    """Record that the task was handed to the broker by a fresh send (submit, restart, a requeue of
    an expired lease): the reaper's re-send back-off starts over.
    """
    session.execute(update(Job).where(Job.id == job_id).values(enqueued_at=time.time(), resends=0))


def mark_send_failed(session: Session, job_id: str) -> None:
    """The reaper's re-send of ``job_id`` did not reach the broker: forget the send it claimed in
    ``reap``, so the next pass tries again instead of waiting out the window.
    """
    session.execute(update(Job).where(Job.id == job_id, Job.status == QUEUED).values(enqueued_at=None))


def _transition(session: Session, job: Job, target: str, action: str, **values) -> Job:
    if job.status not in sources_of(target):
        raise JobStateConflict(job.id, job.status, action)
    result = guarded_write(
        session,
        update(Job)
        .where(Job.id == job.id, Job.status == job.status)
        .values(status=target, updated_at=time.time(), **values),
    )
    if result.rowcount != 1:  # somebody moved it first; report the state they left
        session.refresh(job)
        raise JobStateConflict(job.id, job.status, action)
    if target in TERMINAL:
        record_duration(session, target, _age(job.id, time.time()))
    session.commit()
    session.refresh(job)
    return job


def request_cancel(session: Session, tenant: str, job_id: str) -> Job:
    """A queued job is cancelled at once; a running one is flagged and stops at its next stage boundary."""
    job = get_job(session, tenant, job_id)
    if job.status == QUEUED:
        return _transition(
            session,
            job,
            CANCELLED,
            "cancel",
            stage="cancelled",
            finished_at=time.time(),
            cancel_requested=True,
            error_code="cancelled",
            error_message="cancelled before it started",
        )
    if job.status == RUNNING:
        session.execute(
            update(Job).where(Job.id == job.id).values(cancel_requested=True, updated_at=time.time())
        )
        session.refresh(job)
        return job
    raise JobStateConflict(job.id, job.status, "cancel")


def restart_job(
    session: Session,
    tenant: str,
    job_id: str,
    options: dict | None = None,
    *,
    replace: bool = False,
    method: str | None = None,
) -> Job:
    """Re-run a finished job (optionally with changed options: merged into the stored ones, or
    with ``replace`` the job's whole new option set; ``method`` or ``options["method"]`` changes
    the method); attempts start again from zero.
    """
    job = get_job(session, tenant, job_id)
    if job.status not in TERMINAL:  # RUNNING -> QUEUED belongs to the reaper alone
        raise JobStateConflict(job.id, job.status, "restart")
    merged = dict(options or {}) if replace else {**job.options, **(options or {})}
    return _transition(
        session,
        job,
        QUEUED,
        "restart",
        options=merged,
        method=method or merged.get("method", job.method),
        stage="queued",
        progress=0.0,
        attempts=0,
        lease_owner=None,
        lease_expires_at=None,
        cancel_requested=False,
        error_code=None,
        error_message=None,
        error_details={},
        timings={},
        metrics={},
        artifacts={},
        checkpoints={},
        started_at=None,
        finished_at=None,
        enqueued_at=None,
        webhook_status=None,
        webhook_attempts=0,
    )


def delete_job(session: Session, tenant: str, job_id: str) -> Job:
    """Remove the row (a running worker loses its lease and discards its attempt); returns the row.

    The idempotency keys that created the job are freed with it: the client deleted the job on
    purpose, so the same request with the same key afterwards makes a new job instead of
    replaying a 404 for the one that is gone.
    """
    job = get_job(session, tenant, job_id)
    session.execute(
        delete(IdempotencyRecord).where(
            IdempotencyRecord.tenant == job.tenant,
            IdempotencyRecord.kind == "job",
            IdempotencyRecord.resource_id == job.id,
        )
    )
    session.delete(job)
    session.commit()
    return job


# --------------------------------------------------------------------------- leases (workers)


def claim_job(session: Session, job_id: str, owner: str, lease_seconds: float) -> Job | None:
    """Take the job's lease: QUEUED -> RUNNING, or re-take an expired RUNNING lease.

    Returns None when the job is gone, finished, cancelled, held by a live lease or out of
    attempts: the caller then does nothing (a duplicate delivery is harmless).
    """
    now = time.time()
    claimable = (Job.status == QUEUED) | ((Job.status == RUNNING) & (Job.lease_expires_at < now))
    result = guarded_write(
        session,
        update(Job)
        .where(Job.id == job_id, claimable, Job.attempts < Job.max_attempts, Job.cancel_requested.is_(False))
        .values(
            status=RUNNING,
            lease_owner=owner,
            lease_expires_at=now + lease_seconds,
            attempts=Job.attempts + 1,
            stage="starting",
            started_at=func.coalesce(Job.started_at, now),
            updated_at=now,
        ),
    )
    session.commit()
    if result.rowcount != 1:
        return None
    return find_job(session, job_id)


def renew_lease(
    session: Session,
    job_id: str,
    owner: str,
    lease_seconds: float,
    *,
    stage: str | None = None,
    progress: float | None = None,
) -> bool:
    """Extend the lease (and record progress); returns the job's cancel flag; LeaseLost if not ours."""
    now = time.time()
    values: dict = {"lease_expires_at": now + lease_seconds, "updated_at": now}
    if stage is not None:
        values["stage"] = stage
    if progress is not None:
        values["progress"] = progress
    result = guarded_write(
        session,
        update(Job).where(Job.id == job_id, Job.lease_owner == owner, Job.status == RUNNING).values(**values),
    )
    session.commit()
    if result.rowcount != 1:
        raise LeaseLost(f"job {job_id} is no longer leased by {owner}")
    flag = session.scalar(select(Job.cancel_requested).where(Job.id == job_id))
    return bool(flag)


def record_checkpoints(session: Session, job_id: str, owner: str, checkpoints: dict) -> None:
    """Record the stages this run has completed (``worker.stages``), only under ``owner``'s live
    lease; LeaseLost otherwise (a stale attempt never records its outputs).
    """
    result = guarded_write(
        session,
        update(Job)
        .where(Job.id == job_id, Job.lease_owner == owner, Job.status == RUNNING)
        .values(checkpoints=checkpoints, updated_at=time.time()),
    )
    session.commit()
    if result.rowcount != 1:
        raise LeaseLost(f"job {job_id} is no longer leased by {owner}")


def release_for_retry(
    session: Session, job_id: str, owner: str, *, reason: str, error_code: str
) -> str | None:
    """End this attempt without ending the job: RUNNING -> QUEUED under ``owner``'s lease (its
    checkpoints kept), for a cause that time may cure (a full disk). The reaper re-sends it after
    its back-off. A job already at ``max_attempts`` fails instead with ``error_code`` and
    ``reason``. Returns the status written, None when the lease was lost.
    """
    now = time.time()
    guard = (Job.id == job_id, Job.status == RUNNING, Job.lease_owner == owner)
    retry = dict(status=QUEUED, stage="queued", enqueued_at=now, resends=0)
    give_up = dict(
        status=FAILED,
        stage="failed",
        error_code=error_code,
        error_message=f"{reason}; the job's {{n}} attempts are used up",
        finished_at=now,
        checkpoints={},
    )
    job = find_job(session, job_id)
    if job is None:
        return None
    session.refresh(job)
    values = retry if job.attempts < job.max_attempts else give_up
    if "error_message" in values:
        values["error_message"] = str(values["error_message"]).format(n=job.attempts)
    values.update(lease_owner=None, lease_expires_at=None, updated_at=now)
    written = guarded_write(session, update(Job).where(*guard).values(**values)).rowcount == 1
    if written and values["status"] in TERMINAL:
        record_duration(session, str(values["status"]), _age(job_id, now))
    session.commit()
    return str(values["status"]) if written else None


def finish_job(session: Session, job_id: str, owner: str, status: str, **values) -> None:
    """Move RUNNING -> ``status`` if ``owner`` still holds the lease: the one atomic publish step."""
    if status not in TRANSITIONS[RUNNING] or status == QUEUED:
        raise ValueError(f"not a terminal status: {status}")
    now = time.time()
    result = guarded_write(
        session,
        update(Job)
        .where(Job.id == job_id, Job.lease_owner == owner, Job.status == RUNNING)
        .values(
            status=status,
            lease_owner=None,
            lease_expires_at=None,
            finished_at=now,
            updated_at=now,
            checkpoints={},  # the run is over: its stage outputs are deleted, nothing will resume
            **values,
        ),
    )
    if result.rowcount == 1:
        record_duration(session, status, _age(job_id, now))
    session.commit()
    if result.rowcount != 1:
        raise LeaseLost(f"job {job_id} is no longer leased by {owner}")


@dataclass(frozen=True)
class ReapReport:
    """What one ``reap`` pass changed: job ids by what the caller must do next."""

    requeued: list[str]
    """expired leases with attempts left, back to QUEUED and marked sent (their task must be sent again)"""
    failed: list[str]
    """expired leases now terminal: FAILED (``attempts_exhausted``), or CANCELLED if cancel was asked
    (their checkpoints cleared: nothing resumes a finished run)"""
    resend: list[str]
    """jobs QUEUED longer than their re-send window after their task was last sent (perhaps a lost
    message), oldest first, at most ``max_resends`` of them; already marked sent: send again"""


#: a job's re-send window doubles with each re-send up to this many times (8x the base window): a job
#: merely waiting in a long queue gets a few duplicates, not one per window, and a lost one still
#: waits at most 8x the base window for its next re-send
RESEND_MAX_DOUBLINGS = 3


def resend_window(base: float):
    """SQL expression: how long a QUEUED job waits after its last send before the reaper re-sends
    it, ``base * 2**min(resends, RESEND_MAX_DOUBLINGS)`` (a CASE, portable to SQLite and PostgreSQL).
    """
    whens = [(Job.resends == n, base * 2**n) for n in range(RESEND_MAX_DOUBLINGS)]
    return case(*whens, else_=base * 2**RESEND_MAX_DOUBLINGS)


def reap(session: Session, *, requeue_queued_after: float, max_resends: int | None = None) -> ReapReport:
    """Recover jobs whose worker died: the reaper's one step, safe to run in many processes at once.

    A QUEUED job is re-sent once ``resend_window(requeue_queued_after)`` has passed since its last
    send (a never-sent one, ``requeue_queued_after`` after it was created), at most ``max_resends``
    per pass (None: all), oldest send first so a capped pass never starves a lost message. Each
    re-send is claimed by a guarded UPDATE (last send time -> now, ``resends`` + 1) before it is
    reported, so two reapers never send the same job in the same window.
    """
    now = time.time()
    expired = list(session.scalars(select(Job).where(Job.status == RUNNING, Job.lease_expires_at < now)))
    requeued: list[str] = []
    failed: list[str] = []
    for job in expired:
        guard = (Job.id == job.id, Job.status == RUNNING, Job.lease_owner == job.lease_owner)
        values: dict[str, object]
        if job.cancel_requested:
            values = dict(
                status=CANCELLED,
                stage="cancelled",
                error_code="cancelled",
                lease_owner=None,
                lease_expires_at=None,
                finished_at=now,
                updated_at=now,
                error_message="cancelled while running; the worker stopped before finishing",
                checkpoints={},  # the run is over: nothing will resume from its stages
            )
            target = failed
        elif job.attempts >= job.max_attempts:
            values = dict(
                status=FAILED,
                stage="failed",
                error_code="attempts_exhausted",
                lease_owner=None,
                lease_expires_at=None,
                finished_at=now,
                updated_at=now,
                error_message=f"the worker's lease expired on each of {job.attempts} attempts "
                "(worker killed, out of memory, or the task hangs)",
                checkpoints={},
            )
            target = failed
        else:
            # marked sent now (the caller sends it): the lost-message SELECT below must not pick
            # it up again in this same pass, and its re-send back-off starts over
            values = dict(
                status=QUEUED,
                stage="queued",
                lease_owner=None,
                lease_expires_at=None,
                updated_at=now,
                enqueued_at=now,
                resends=0,
            )
            target = requeued
        if guarded_write(session, update(Job).where(*guard).values(**values)).rowcount == 1:
            target.append(job.id)
            if values["status"] in TERMINAL:
                record_duration(session, str(values["status"]), _age(job.id, now))
    never_sent = Job.enqueued_at.is_(None) & (Job.created_at < now - requeue_queued_after)
    due = (Job.enqueued_at + resend_window(requeue_queued_after) < now) | never_sent
    stale = (
        select(Job.id, Job.enqueued_at)
        .where(Job.status == QUEUED, due)
        .order_by(func.coalesce(Job.enqueued_at, Job.created_at), Job.seq)
        .limit(max_resends)
    )
    resend: list[str] = []
    for job_id, last_sent in session.execute(stale).all():
        # another reaper may have re-sent it since the SELECT: only one of them wins this UPDATE
        unchanged = Job.enqueued_at.is_(None) if last_sent is None else Job.enqueued_at == last_sent
        claim = update(Job).where(Job.id == job_id, Job.status == QUEUED, unchanged)
        if guarded_write(session, claim.values(enqueued_at=now, resends=Job.resends + 1)).rowcount == 1:
            resend.append(job_id)
    session.commit()
    return ReapReport(requeued=requeued, failed=failed, resend=resend)


def set_webhook_state(session: Session, job_id: str, state: str, attempts: int) -> None:
    """Record the webhook's delivery state (``retrying``, ``delivered``, ``failed``) and its attempts so
    far on the job's row.
    """
    session.execute(
        update(Job).where(Job.id == job_id).values(webhook_status=state, webhook_attempts=attempts)
    )
    session.commit()


# --------------------------------------------------------------------------- idempotency


def check_idempotency(session: Session, tenant: str, key: str, request_hash: str) -> IdempotencyRecord | None:
    """The earlier record for ``key`` if the same request; IdempotencyConflict if another; None if new."""
    record = session.scalars(
        select(IdempotencyRecord).where(IdempotencyRecord.tenant == tenant, IdempotencyRecord.key == key)
    ).first()
    if record is not None and record.request_hash != request_hash:
        raise IdempotencyConflict(key)
    return record


def save_idempotency(
    session: Session, tenant: str, key: str, request_hash: str, kind: str, resource_id: str
) -> None:
    """Record that ``key`` created ``resource_id`` (a job or batch) from the request with digest
    ``request_hash``; the flush raises ``IntegrityError`` when a concurrent request saved the same key
    first.
    """
    session.add(
        IdempotencyRecord(
            tenant=tenant, key=key, request_hash=request_hash, kind=kind, resource_id=resource_id
        )
    )
    session.flush()


# --------------------------------------------------------------------------- batches and uploads


def create_batch(session: Session, tenant: str, meta: dict) -> Batch:
    """A new batch of ``tenant`` (flushed, not committed)."""
    batch = Batch(id=new_id(), tenant=tenant, meta=meta, created_at=time.time())
    session.add(batch)
    session.flush()
    return batch


def get_batch(session: Session, tenant: str, batch_id: str) -> Batch:
    """The batch, if it exists and belongs to ``tenant``; ``BatchNotFound`` otherwise (another tenant's
    batch is reported the same way).
    """
    if not storable(batch_id):
        raise BatchNotFound(batch_id)
    batch = session.scalars(select(Batch).where(Batch.id == batch_id, Batch.tenant == tenant)).first()
    if batch is None:
        raise BatchNotFound(batch_id)
    return batch


def batch_jobs(session: Session, batch_id: str) -> list[Job]:
    """The jobs of the batch, in submission order."""
    return list(session.scalars(select(Job).where(Job.batch_id == batch_id).order_by(Job.seq)))


def create_upload(session: Session, tenant: str, filename: str, size: int) -> Upload:
    """A new open upload of ``tenant`` declared ``size`` bytes long (flushed, not committed)."""
    upload = Upload(id=new_id(), tenant=tenant, filename=filename, size=size, created_at=time.time())
    session.add(upload)
    session.flush()
    return upload


def open_uploads(session: Session, tenant: str) -> int:
    """How many open (not yet committed) uploads ``tenant`` holds."""
    query = select(func.count()).where(Upload.tenant == tenant, Upload.status == "open")
    return int(session.scalar(query) or 0)


def open_uploads_before(session: Session, cutoff: float) -> list[Upload]:
    """Every tenant's open uploads created before ``cutoff`` (epoch seconds)."""
    return list(session.scalars(select(Upload).where(Upload.status == "open", Upload.created_at < cutoff)))


def jobs_reading(session: Session, key: str) -> list[str]:
    """Ids of the jobs whose input is the stored file ``key``."""
    return list(session.scalars(select(Job.id).where(Job.input_key == key)))


def get_upload(session: Session, tenant: str, upload_id: str) -> Upload:
    """The upload, if it exists and belongs to ``tenant``; ``UploadNotFound`` otherwise (another tenant's
    upload is reported the same way).
    """
    if not storable(upload_id):
        raise UploadNotFound(upload_id)
    upload = session.scalars(select(Upload).where(Upload.id == upload_id, Upload.tenant == tenant)).first()
    if upload is None:
        raise UploadNotFound(upload_id)
    return upload
