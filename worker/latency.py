"""Job durations as a cumulative histogram kept in the job store, so every API process serves the
same series and it never goes down (``rate()`` and latency SLOs work across restarts and deletes).

A job's duration is from its submission to its terminal state (queue wait included, what a
scanning station waits for); a restarted job counts again when it ends again. The counts are
incremented in the transaction that ends the job, by one UPDATE over the bucket rows whose bound
is at least the duration, so concurrent workers never lose an increment. The bucket rows exist
from the migration that made the table (``0005``): changing ``JOB_DURATION_BUCKETS`` needs a
migration.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import BigInteger, Float, Integer, String, case, or_, select, update
from sqlalchemy.orm import Mapped, Session, mapped_column
from sqlalchemy.sql.elements import ColumnElement

from worker.tables import Base

#: upper bounds (seconds) of the job duration histogram; a last bucket (+Inf) follows
JOB_DURATION_BUCKETS = (1.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0, 3600.0, 7200.0, 21600.0)
#: the terminal states a duration is recorded for
DURATION_STATUSES = ("succeeded", "failed", "cancelled")


class JobDurationBucket(Base):
    """One cumulative bucket of the job duration histogram of one terminal state."""

    __tablename__ = "c2r3d_job_durations"

    status: Mapped[str] = mapped_column(String(16), primary_key=True)
    bucket: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    """index into ``JOB_DURATION_BUCKETS``; ``len(JOB_DURATION_BUCKETS)`` is +Inf"""
    le: Mapped[float | None] = mapped_column(Float, default=None)
    """the bucket's upper bound in seconds; None: +Inf (the row that also holds the sum)"""
    count: Mapped[int] = mapped_column(BigInteger, default=0)
    total: Mapped[float] = mapped_column(Float, default=0.0)
    """sum of the recorded durations (seconds), kept on the +Inf row only"""


def bucket_rows() -> list[dict[str, Any]]:
    """Every (status, bucket) row at zero: what the migration inserts."""
    bounds: list[float | None] = [*JOB_DURATION_BUCKETS, None]
    return [
        {"status": status, "bucket": i, "le": le, "count": 0, "total": 0.0}
        for status in DURATION_STATUSES
        for i, le in enumerate(bounds)
    ]


def record_duration(session: Session, status: str, seconds: float | ColumnElement) -> None:
    """Count one job that ended in ``status`` after ``seconds`` (a number or a SQL expression, e.g.
    ``now - Job.created_at`` of the job's row) in the caller's transaction.
    """
    if status not in DURATION_STATUSES:
        return
    row = JobDurationBucket
    statement = update(row).where(row.status == status, or_(row.le.is_(None), row.le >= seconds))
    if isinstance(seconds, ColumnElement):
        # a job row gone from under the expression counts nothing rather than a NULL sum
        statement = statement.where(seconds.is_not(None))
    session.execute(
        statement.values(
            count=row.count + 1, total=case((row.le.is_(None), row.total + seconds), else_=row.total)
        ).execution_options(synchronize_session=False)
    )


def duration_histograms(session: Session) -> dict[str, dict[str, Any]]:
    """The histogram per terminal state: status -> {"buckets": [(upper bound as text, cumulative
    count), ..., ("+Inf", count)], "sum": seconds}.
    """
    out: dict[str, dict[str, Any]] = {}
    rows = session.execute(
        select(JobDurationBucket).order_by(JobDurationBucket.status, JobDurationBucket.bucket)
    )
    for (b,) in rows:
        entry = out.setdefault(b.status, {"buckets": [], "sum": 0.0})
        entry["buckets"].append(("+Inf" if b.le is None else repr(float(b.le)), int(b.count)))
        if b.le is None:
            entry["sum"] = float(b.total)
    return out
