"""Worker process entry point (``c2r3d worker``, ``python -m worker [ROLE]``) and the lease
reaper that runs inside it.

Roles (``ROLES``): ``reconstruct`` consumes the GPU queue; ``webhooks`` consumes the webhook queue
in a pool of its own, so that a slow receiver never holds a reconstruction slot; ``all`` (the
default) is a reconstruction worker that keeps a webhook pool as a supervised child process.
The reaper runs as a thread of a reconstruction worker's main process, one per worker machine;
several reapers at once are safe because every change they make is a guarded UPDATE.
"""

from __future__ import annotations

import logging
import os
import sys
import threading

from celery import Celery
from celery.signals import worker_process_init

from worker import db, jobs
from worker.artifacts import ArtifactStore
from worker.celery_app import create_celery_app, task_sender
from worker.runner import ReconstructFn, remove_abandoned_attempts
from worker.settings import Settings, settings_env
from worker.stores import get_store
from worker.submit import TaskSender
from worker.supervise import ChildSupervisor
from worker.tasks import register_tasks

log = logging.getLogger(__name__)

#: what a worker process consumes (module docstring)
ROLES = ("all", "reconstruct", "webhooks")
#: the Celery node name of a webhook pool (``%h``: the host name)
WEBHOOK_NODE = "webhooks@%h"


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


def worker_argv(
    settings: Settings,
    role: str,
    queues: list[str] | None = None,
    concurrency: int | None = None,
    loglevel: str = "INFO",
    hostname: str | None = None,
) -> list[str]:
    """The Celery worker arguments of ``role``: its queues, pool size and node name."""
    webhooks = role == "webhooks"
    default_queues = [settings.cpu_queue] if webhooks else [settings.gpu_queue]
    pool_size = settings.webhook_concurrency if webhooks else settings.worker_concurrency
    argv = [
        "worker",
        f"--queues={','.join(queues or default_queues)}",
        f"--concurrency={concurrency or pool_size}",
        "--pool=prefork",
        f"--loglevel={loglevel}",
        "--without-gossip",
        "--without-mingle",
    ]
    if hostname or webhooks:
        argv.append(f"--hostname={hostname or WEBHOOK_NODE}")
    return argv


def run_worker(
    settings: Settings,
    *,
    role: str = "all",
    queues: list[str] | None = None,
    concurrency: int | None = None,
    reconstruct: ReconstructFn | None = None,
    loglevel: str = "INFO",
    hostname: str | None = None,
) -> None:
    """Run a Celery worker of ``role`` (prefork pool, so time limits apply); a reconstruction
    worker also runs the reaper, and with role ``all`` its webhook pool. Blocks until stopped.
    """
    if role not in ROLES:
        raise ValueError(f"unknown worker role {role!r}; one of {', '.join(ROLES)}")
    db.init_db(settings.resolved_database_url)
    app = build_worker_app(settings, reconstruct)
    argv = worker_argv(settings, role, queues, concurrency, loglevel, hostname)
    if role == "webhooks":
        _configure_orm()
        worker_process_init.connect(_after_fork, weak=False)
        app.worker_main(argv)
        return
    settings.resolved_artifact_root.mkdir(parents=True, exist_ok=True)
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
    webhook_pool = None
    if role == "all":
        env = {**os.environ, **settings_env(settings)}
        webhook_pool = ChildSupervisor([sys.executable, "-m", "worker", "webhooks"], env, "webhook pool")
        webhook_pool.start()
    try:
        app.worker_main(argv)
    finally:
        reaper.stopped.set()
        if webhook_pool is not None:
            webhook_pool.stop()


def main(argv: list[str] | None = None) -> None:
    """``python -m worker [ROLE]``: a worker of ``ROLE`` (default ``all``) configured from the
    environment (``C2R3D_*``).
    """
    from worker.settings import get_settings

    args = sys.argv[1:] if argv is None else argv
    role = args[0] if args else "all"
    if role not in ROLES:
        sys.exit(f"usage: python -m worker [{'|'.join(ROLES)}]")
    from worker.logs import configure_logging

    settings = get_settings()
    configure_logging(settings)
    run_worker(settings, role=role)
