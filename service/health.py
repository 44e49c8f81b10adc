"""Readiness checks and the Prometheus collector (read from the job store at scrape time, so every
API process reports the same cluster-wide numbers).
"""

from __future__ import annotations

import functools
import time

from prometheus_client.core import GaugeMetricFamily, HistogramMetricFamily
from sqlalchemy import select, text

from worker import jobs
from worker.artifacts import ArtifactStore
from worker.db import MIGRATIONS, SchemaOutdated, current_revision, session_scope
from worker.latency import duration_histograms
from worker.settings import Settings

RECENT_JOBS = 1000
"""stage-seconds summaries cover the latest this many finished jobs"""


def check_database(settings: Settings) -> str:
    """``"ok"`` when the job store answers a query; raises the driver's error otherwise."""
    with session_scope(settings.resolved_database_url) as session:
        session.execute(text("SELECT 1"))
    return "ok"


@functools.cache
def _known_revisions() -> tuple[str, frozenset[str]]:
    """This code's migration head and every revision it knows (read once: they ship with the code)."""
    from alembic.script import ScriptDirectory

    script = ScriptDirectory(str(MIGRATIONS))
    head = script.get_current_head()
    assert head is not None, "the migrations ship with the code: there is always a head"
    return head, frozenset(r.revision for r in script.walk_revisions())


def check_schema(settings: Settings) -> str:
    """The job store's Alembic revision against this code's head; ``SchemaOutdated`` when it is
    behind (or unversioned). A revision this code does not know is newer code's migration (a
    rolling upgrade): ready, since migrations only add what older code ignores, but said so.
    """
    head, known = _known_revisions()
    current = current_revision(settings.resolved_database_url)
    if current == head:
        return f"at {head} (head)"
    if current is None or current in known:
        raise SchemaOutdated(
            f"the schema is at {current or 'no revision'}, this code needs {head}: run `c2r3d db upgrade` "
            "(or start with C2R3D_DATABASE_AUTO_MIGRATE=true)"
        )
    return f"at {current}, newer than this code's head {head}"


def check_broker(settings: Settings) -> str:
    """``"ok"`` when the broker accepts a connection; raises kombu's connection error otherwise, after
    short timeouts and a single retry (a readiness probe must answer quickly).
    """
    from kombu import Connection

    with Connection(settings.broker_url, connect_timeout=2, transport_options={"max_retries": 0}) as conn:
        conn.ensure_connection(max_retries=1, timeout=2)
    return "ok"


def check_storage(store: ArtifactStore) -> str:
    """``"ok"`` when the artifact store can be written; raises the store's error otherwise."""
    store.check()
    return "ok"


def check_weights(settings: Settings) -> str:
    """Learned methods' weights, through the method registry: the default method's are checked
    (``MethodSpec.ready``: present and matching their SHA-256, without importing torch); raises
    WeightsUnavailable when they are not and weights are required.
    """
    from models.errors import WeightsUnavailable
    from models.pipeline import DEFAULT_METHOD, available_methods, get_method

    learned = [m.name for m in available_methods() if m.learned]
    if not learned:
        message = "no learned method registered"
        if settings.require_weights:
            raise WeightsUnavailable(message)
        return message
    default = get_method(DEFAULT_METHOD)
    if default.ready is not None:
        try:
            default.ready()
        except WeightsUnavailable as exc:
            if settings.require_weights:
                raise
            return f"default method {default.name} cannot run: {exc}"
    return f"registered: {', '.join(learned)}; default {default.name} ready"


def readiness(settings: Settings, store: ArtifactStore) -> dict[str, tuple[bool, str]]:
    """Every readiness check by name (database, schema, broker, storage, weights) -> (passed, detail); a
    failing check's detail is its error, shortened. Never raises: one check's failure does not hide the
    others.
    """
    checks = {
        "database": lambda: check_database(settings),
        "schema": lambda: check_schema(settings),
        "broker": lambda: check_broker(settings),
        "storage": lambda: check_storage(store),
        "weights": lambda: check_weights(settings),
    }
    out = {}
    for name, check in checks.items():
        try:
            out[name] = (True, check())
        except Exception as exc:  # readiness reports every failure instead of raising the first
            out[name] = (False, f"{type(exc).__name__}: {exc}"[:300])
    return out


class JobStoreCollector:
    """Jobs by state, queue depth, per-stage seconds of recent jobs, attempts, webhook outcomes."""

    def __init__(self, settings: Settings):
        self.settings = settings

    def collect(self):
        """The Prometheus metric families of the job store, read in one session at scrape time: jobs by
        state, queue depth, per-stage seconds and attempts of the latest ``RECENT_JOBS`` finished jobs,
        webhook outcomes and error codes.
        """
        started = time.perf_counter()
        with session_scope(self.settings.resolved_database_url) as session:
            counts = jobs.counts_by_status(session)
            recent = session.execute(
                select(jobs.Job.timings, jobs.Job.attempts, jobs.Job.webhook_status, jobs.Job.error_code)
                .where(jobs.Job.status.in_(jobs.TERMINAL))
                .order_by(jobs.Job.seq.desc())
                .limit(RECENT_JOBS)
            ).all()
            durations = duration_histograms(session)
        by_state = GaugeMetricFamily("c2r3d_jobs", "jobs in the store by state", labels=["state"])
        for state, n in counts.items():
            by_state.add_metric([state], n)
        yield by_state
        yield GaugeMetricFamily("c2r3d_queue_depth", "jobs waiting for a worker", value=counts[jobs.QUEUED])
        stage_sum: dict[str, float] = {}
        stage_count: dict[str, int] = {}
        retried = 0
        webhooks: dict[str, int] = {}
        errors: dict[str, int] = {}
        for timings, attempts, webhook, error_code in recent:
            for stage, seconds in (timings or {}).items():
                if isinstance(seconds, (int, float)):
                    stage_sum[stage] = stage_sum.get(stage, 0.0) + float(seconds)
                    stage_count[stage] = stage_count.get(stage, 0) + 1
            retried += int((attempts or 0) > 1)
            if webhook:
                webhooks[webhook] = webhooks.get(webhook, 0) + 1
            if error_code:
                errors[error_code] = errors.get(error_code, 0) + 1
        # a window over recent jobs goes down as well as up: gauges, not a summary that rate() would misread
        stage_mean = GaugeMetricFamily(
            "c2r3d_recent_stage_seconds",
            f"mean seconds per pipeline stage over the latest {RECENT_JOBS} finished jobs",
            labels=["stage"],
        )
        stage_jobs = GaugeMetricFamily(
            "c2r3d_recent_stage_jobs",
            f"of the latest {RECENT_JOBS} finished jobs, those that timed the stage",
            labels=["stage"],
        )
        for stage in sorted(stage_sum):
            stage_mean.add_metric([stage], stage_sum[stage] / stage_count[stage])
            stage_jobs.add_metric([stage], stage_count[stage])
        yield stage_mean
        yield stage_jobs
        duration = HistogramMetricFamily(
            "c2r3d_job_duration_seconds",
            "seconds from submission to the end of a job, by how it ended (cumulative, kept in the job store)",
            labels=["status"],
        )
        for status, entry in sorted(durations.items()):
            duration.add_metric([status], entry["buckets"], sum_value=entry["sum"])
        yield duration
        yield GaugeMetricFamily(
            "c2r3d_jobs_retried",
            f"of the latest {RECENT_JOBS} finished jobs, those that needed more than one attempt",
            value=retried,
        )
        failures = GaugeMetricFamily(
            "c2r3d_job_errors", f"error codes of the latest {RECENT_JOBS} finished jobs", labels=["code"]
        )
        for code, n in sorted(errors.items()):
            failures.add_metric([code], n)
        yield failures
        hooks = GaugeMetricFamily(
            "c2r3d_webhooks", f"webhook outcomes of the latest {RECENT_JOBS} finished jobs", labels=["status"]
        )
        for status, n in sorted(webhooks.items()):
            hooks.add_metric([status], n)
        yield hooks
        scrape = GaugeMetricFamily(
            "c2r3d_metrics_scrape_duration_seconds", "time this scrape spent reading the job store"
        )
        scrape.add_metric([], time.perf_counter() - started)
        yield scrape
