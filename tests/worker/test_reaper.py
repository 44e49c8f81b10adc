"""``worker.main.reap_once``: the reaper pass re-sends the tasks of recovered jobs."""

from __future__ import annotations

import time

from sqlalchemy import update

from worker import jobs
from worker.db import session_scope
from worker.main import reap_once


def test_reap_once_requeues_expired_lease_and_sends_its_task(settings):
    with session_scope(settings.resolved_database_url) as s:
        job_id = jobs.create_job(
            s, tenant="acme", method="poisson", input_key="k", input_format="ply", max_attempts=3
        ).id
        s.commit()
        jobs.claim_job(s, job_id, "dead-worker", 5)
        s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(lease_expires_at=time.time() - 1))
    sent = []
    report = reap_once(settings, sent.append)
    assert report.requeued == [job_id] and sent == [job_id]
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.get_job(s, None, job_id)
        assert job.status == jobs.QUEUED and job.enqueued_at is not None


def test_reap_once_broker_down_keeps_the_job_for_the_next_pass(settings):
    with session_scope(settings.resolved_database_url) as s:
        job_id = jobs.create_job(s, tenant="acme", method="poisson", input_key="k", input_format="ply").id
        s.commit()

    def down(_job_id):
        raise ConnectionError("broker down")

    stale = settings.model_copy(update={"requeue_queued_after_seconds": -1})
    assert reap_once(stale, down).resend == [job_id]
    sent = []
    assert reap_once(stale, sent.append).resend == [job_id] and sent == [job_id]
