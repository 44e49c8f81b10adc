"""Worker process entry point (``c2r3d worker``) and the lease reaper that runs inside it.

The reaper runs as a thread of the worker's main process, one per worker machine; several
reapers at once are safe because every change they make is a guarded UPDATE.
"""

from __future__ import annotations

import logging
import threading

from celery import Celery
from celery.signals import worker_process_init

from worker import db, jobs
from worker.artifacts import ArtifactStore, get_store
from worker.celery_app import create_celery_app, task_sender
from worker.runner import ReconstructFn, remove_abandoned_attempts
from worker.settings import Settings
from worker.submit import TaskSender
from worker.tasks import register_tasks

log = logging.getLogger(__name__)


def reap_once(settings: Settings, send: TaskSender, store: ArtifactStore | None = None) -> jobs.ReapReport:
    """One reaper pass: expire dead leases, then re-send the tasks of jobs that need one, and
    delete the files of the attempts whose lease it took (``remove_abandoned_attempts``: a requeued
    job keeps those its checkpoints name, for the next attempt to resume from; an ended one keeps
    none). ``store``: the artifact store (default: the settings').
    """
    with db.session_scope(settings.resolved_database_url) as session:
        report = jobs.reap(
            session,
            requeue_queued_after=settings.requeue_queued_after_seconds,
            max_resends=settings.reaper_max_resends_per_pass,
        )
        # reap has already marked these sent (and counted the re-sends): a failed send is unmarked
        # so the next pass tries again instead of waiting out the window
        for job_id in report.requeued + report.resend:
            try:
                send(job_id)
            except Exception:
                log.exception("reaper: could not send job %s", job_id)
                jobs.mark_send_failed(session, job_id)
    if report.requeued or report.failed:
        store = store if store is not None else get_store(settings.resolved_artifact_root, settings)
        for job_id in report.requeued + report.failed:
            remove_abandoned_attempts(job_id, store, settings)
    if report.requeued or report.failed or report.resend:
        log.warning(
            "reaper: requeued %s, ended %s, re-sent %s", report.requeued, report.failed, report.resend
        )
    return report


class Reaper(threading.Thread):
    """The lease reaper of one worker machine: a daemon thread running ``reap_once`` every
    ``reaper_interval_seconds`` until ``stopped`` is set.
    """

    def __init__(self, settings: Settings, send: TaskSender):
        super().__init__(name="c2r3d-reaper", daemon=True)
        self.settings, self.send = settings, send
        self.store = get_store(settings.resolved_artifact_root, settings)
        self.stopped = threading.Event()

    def run(self) -> None:
        """Reaper passes until stopped; a failed pass is logged and the next one runs as usual."""
        while not self.stopped.wait(self.settings.reaper_interval_seconds):
            try:
                reap_once(self.settings, self.send, self.store)
            except Exception:  # a database hiccup must not kill the reaper
                log.exception("reaper pass failed")


def build_worker_app(settings: Settings, reconstruct: ReconstructFn | None = None) -> Celery:
    """The worker's Celery app with its tasks registered; ``reconstruct`` replaces the pipeline
    (``models.reconstruct.reconstruct``) when given.
    """
    app = create_celery_app(settings)
    register_tasks(app, settings, reconstruct=reconstruct)
    return app


def _warm_registry() -> None:
    from models.pipeline import available_methods

    try:
        available_methods()  # imports the method modules (torch for the networks)
    except Exception:  # a broken method module shows up on the job that uses it, with its error code
        log.exception("warming the method registry failed")


def _configure_orm() -> None:
    """Configure every SQLAlchemy mapper now, in the parent: a mapper's first query configures it
    under a process-wide lock, and a pool child forked while the reaper thread held that lock
    waited on it forever (seen in CI: the child stuck in ``claim_job``'s first UPDATE).
    """
    from sqlalchemy.orm import configure_mappers

    configure_mappers()


def _after_fork(**_kwargs) -> None:
    db.reset_after_fork()


def run_worker(
    settings: Settings,
    *,
    queues: list[str] | None = None,
    concurrency: int | None = None,
    reconstruct: ReconstructFn | None = None,
    loglevel: str = "INFO",
    hostname: str | None = None,
) -> None:
    """Run a Celery worker (prefork pool, so time limits apply) plus the reaper; blocks until stopped."""
    db.init_db(settings.resolved_database_url)
    settings.resolved_artifact_root.mkdir(parents=True, exist_ok=True)
    app = build_worker_app(settings, reconstruct)
    # Import the method registry here, once, before the reaper thread starts and before the pool
    # forks: children inherit the loaded modules and never import native libraries themselves.
    # Importing in each child (a warm-up thread, then the task waiting for it) hung a child on its
    # first task for minutes in the chaos bench: a fork taken while another thread of the parent
    # held a lock leaves that lock held for good in the child.
    _warm_registry()
    _configure_orm()
    worker_process_init.connect(_after_fork, weak=False)
    reaper = Reaper(settings, task_sender(app, settings))
    reaper.start()
    argv = [
        "worker",
        f"--queues={','.join(queues or [settings.gpu_queue, settings.cpu_queue])}",
        f"--concurrency={concurrency or settings.worker_concurrency}",
        "--pool=prefork",
        f"--loglevel={loglevel}",
        "--without-gossip",
        "--without-mingle",
    ]
    if hostname:
        argv.append(f"--hostname={hostname}")
    try:
        app.worker_main(argv)
    finally:
        reaper.stopped.set()


def main() -> None:
    """``python -m worker``: a worker configured from the environment (``C2R3D_*``)."""
    from worker.settings import get_settings

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    run_worker(get_settings())
