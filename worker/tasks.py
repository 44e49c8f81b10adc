"""The Celery tasks: thin, named, taking a job id only; all logic is in ``worker.runner``."""

from __future__ import annotations

import logging

from celery import Celery

from worker.celery_app import RECONSTRUCT_TASK, WEBHOOK_TASK, webhook_sender
from worker.runner import ReconstructFn, run_job
from worker.settings import Settings
from worker.stores import get_store
from worker.webhooks import WebhookFailed, deliver_job_webhook, mark_webhook_failed

log = logging.getLogger(__name__)


def register_tasks(app: Celery, settings: Settings, reconstruct: ReconstructFn | None = None) -> None:
    """Register ``c2r3d.reconstruct`` and ``c2r3d.webhook`` on ``app``.

    ``reconstruct`` defaults to ``models.reconstruct.reconstruct`` (the runner's default).
    """
    send_webhook = webhook_sender(app, settings)

    @app.task(name=RECONSTRUCT_TASK, acks_late=True, ignore_result=True)
    def reconstruct_task(job_id: str) -> None:
        store = get_store(settings.resolved_artifact_root)
        if reconstruct is None:
            run_job(job_id, settings=settings, store=store, send_webhook=send_webhook)
        else:
            run_job(
                job_id, settings=settings, store=store, reconstruct=reconstruct, send_webhook=send_webhook
            )

    @app.task(
        name=WEBHOOK_TASK,
        bind=True,
        acks_late=True,
        ignore_result=True,
        max_retries=max(0, settings.webhook_max_attempts - 1),
        # a backstop only: a delivery ends at its own deadline; past this the pool child is replaced
        time_limit=int(settings.webhook_timeout_seconds) + 30,
    )
    def webhook_task(self, job_id: str) -> None:
        try:
            deliver_job_webhook(job_id, settings, attempt=self.request.retries + 1)
        except WebhookFailed as exc:
            if self.request.retries >= self.max_retries:
                log.warning(
                    "job %s: webhook given up after %d attempts: %s", job_id, self.request.retries + 1, exc
                )
                mark_webhook_failed(settings, job_id, self.request.retries + 1)
                return
            raise self.retry(countdown=settings.webhook_backoff_seconds * 2**self.request.retries) from exc
