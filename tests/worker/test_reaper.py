"""``worker.main.reap_once``: the reaper pass re-sends the tasks of recovered jobs and deletes
the files of the attempts whose lease it took, but those a resumed attempt may still use."""

from __future__ import annotations

import time

from sqlalchemy import update

from worker import jobs, stages
from worker.artifacts import attempt_prefix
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


def claimed_by(settings, store, job_id: str, owner: str, *, checkpoint: bool) -> str:
    """Claim ``job_id`` as ``owner``, leave a stage output in its attempt directory (recorded on
    the row when ``checkpoint``), then let the lease expire as if the worker died; returns the
    attempt's directory."""
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.claim_job(s, job_id, owner, 5)
        attempt = attempt_prefix(job_id, job.attempts, owner)
        saved = stages.save(store, f"{stages.stage_prefix(attempt, 'load')}/cloud.npz", b"parsed scan")
        if checkpoint:
            records = {**job.checkpoints, "load": stages.checkpoint("fp", {"cloud.npz": saved})}
            jobs.record_checkpoints(s, job_id, owner, records)
        s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(lease_expires_at=time.time() - 1))
    return attempt


def new_job(settings, max_attempts: int) -> str:
    with session_scope(settings.resolved_database_url) as s:
        return jobs.create_job(
            s, tenant="acme", method="poisson", input_key="k", input_format="ply", max_attempts=max_attempts
        ).id


def attempt_dirs(store, job_id: str) -> set[str]:
    return {stages.attempt_of(key) for key in store.list(f"jobs/{job_id}/attempts")}


def test_reaper_failing_a_job_deletes_its_attempts_files_and_checkpoints(settings, store):
    job_id = new_job(settings, max_attempts=1)
    attempt = claimed_by(settings, store, job_id, "dead-worker", checkpoint=True)
    assert attempt_dirs(store, job_id) == {attempt}

    report = reap_once(settings, [].append, store)
    assert report.failed == [job_id]
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.get_job(s, None, job_id)
        assert (job.status, job.error_code, job.checkpoints) == (jobs.FAILED, "attempts_exhausted", {})
    assert store.list(f"jobs/{job_id}") == []


def test_reaper_requeue_keeps_the_checkpointed_attempt_and_deletes_the_others(settings, store):
    job_id = new_job(settings, max_attempts=3)
    first = claimed_by(settings, store, job_id, "worker-one", checkpoint=True)
    assert reap_once(settings, [].append, store).requeued == [job_id]
    assert attempt_dirs(store, job_id) == {first}  # the next attempt resumes from its load stage

    second = claimed_by(settings, store, job_id, "worker-two", checkpoint=False)
    assert attempt_dirs(store, job_id) == {first, second}
    assert reap_once(settings, [].append, store).requeued == [job_id]
    assert attempt_dirs(store, job_id) == {first}  # nothing on the row names the second's files
