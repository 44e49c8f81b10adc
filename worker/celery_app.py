"""The Celery application, built from settings (never at import time).

Reliability settings and why:
- ``task_acks_late`` + ``task_reject_on_worker_lost``: a task whose worker dies is delivered
  again instead of being lost; the job row's lease and attempt cap (``worker.jobs``) make the
  redelivery safe and stop a poison task from looping (celery/celery#5641).
- ``worker_prefetch_multiplier = 1``: a worker holds one message at a time, so cancelling a
  queued job is never defeated by a prefetched copy, and long jobs do not starve other workers.
- ``visibility_timeout`` > ``task_time_limit`` (checked by ``Settings``): Redis re-delivers an
  unacked message after the visibility timeout, so it must outlive the longest task (#5935).
- ``task_ignore_result``: the job row is the record; nothing is stored in a result backend.
"""

from __future__ import annotations

from celery import Celery

from worker.settings import Settings

RECONSTRUCT_TASK = "c2r3d.reconstruct"
WEBHOOK_TASK = "c2r3d.webhook"


def create_celery_app(settings: Settings) -> Celery:
    """The Celery app of ``settings``' broker with the reliability settings of the module docstring,
    reconstructions routed to the GPU queue and webhooks to the CPU queue.
    """
    app = Celery("c2r3d", broker=settings.broker_url, set_as_current=False)
    soft = max(1, settings.task_time_limit - 30)
    app.conf.update(
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_ignore_result=True,
        result_backend=None,
        task_time_limit=settings.task_time_limit,
        task_soft_time_limit=soft,
        broker_transport_options={"visibility_timeout": settings.visibility_timeout},
        broker_connection_retry_on_startup=True,
        broker_connection_timeout=5,
        task_default_queue=settings.gpu_queue,
        task_routes={
            RECONSTRUCT_TASK: {"queue": settings.gpu_queue},
            WEBHOOK_TASK: {"queue": settings.cpu_queue},
        },
        task_serializer="json",
        accept_content=["json"],
        worker_hijack_root_logger=False,
        worker_send_task_events=False,
        enable_utc=True,
    )
    return app


def task_sender(app: Celery, settings: Settings):
    """``TaskSender`` for ``worker.submit``: the job id only, by task name (no import of the task)."""

    def send(job_id: str) -> None:
        app.send_task(RECONSTRUCT_TASK, args=[job_id], queue=settings.gpu_queue)

    return send


def webhook_sender(app: Celery, settings: Settings):
    """The sender of a job's webhook task: the job id only, by task name, on the CPU queue
    (``worker.runner`` calls it when a job with a callback URL ends).
    """

    def send(job_id: str) -> None:
        app.send_task(WEBHOOK_TASK, args=[job_id], queue=settings.cpu_queue)

    return send
