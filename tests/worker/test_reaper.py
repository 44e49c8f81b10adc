"""``worker.main.reap_once``: the reaper pass re-sends the tasks of recovered jobs and deletes
the files of the attempts whose lease it took, but those a resumed attempt may still use.
"""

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
    attempt's directory.
    """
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


def queued_jobs_sent_ago(settings, ages: list[float]) -> list[str]:
    """QUEUED jobs whose task was last sent ``ages`` seconds ago (in that order); their ids."""
    ids = []
    with session_scope(settings.resolved_database_url) as s:
        for age in ages:
            job_id = jobs.create_job(s, tenant="acme", method="poisson", input_key="k", input_format="ply").id
            jobs.mark_enqueued(s, job_id)
            s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(enqueued_at=time.time() - age))
            ids.append(job_id)
    return ids


def sent_ago(settings, job_id: str, age: float) -> None:
    with session_scope(settings.resolved_database_url) as s:
        s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(enqueued_at=time.time() - age))


def test_a_backlog_is_resent_at_most_the_cap_per_pass_oldest_first_and_not_again_within_the_window(settings):
    window = settings.model_copy(
        update={"requeue_queued_after_seconds": 60, "reaper_max_resends_per_pass": 3}
    )
    backlog = queued_jobs_sent_ago(window, [100 + n for n in range(7, -1, -1)])  # 8 stale, oldest first
    fresh = queued_jobs_sent_ago(window, [10])  # sent 10 s ago: still inside its window

    passes = []
    for _ in range(4):
        sent = []
        reap_once(window, sent.append)
        passes.append(sent)
    assert passes == [backlog[0:3], backlog[3:6], backlog[6:8], []]  # the cap, then nothing inside the window
    with session_scope(window.resolved_database_url) as s:
        assert {jobs.get_job(s, None, j).resends for j in backlog} == {1}
        assert jobs.get_job(s, None, fresh[0]).resends == 0


def test_a_lost_message_is_resent_after_the_window_and_each_resend_doubles_the_wait(settings):
    window = settings.model_copy(update={"requeue_queued_after_seconds": 60})
    (job_id,) = queued_jobs_sent_ago(window, [50])  # its message was lost, but the window has not passed
    sent = []
    reap_once(window, sent.append)
    assert sent == []

    sent_ago(window, job_id, 61)
    reap_once(window, sent.append)
    assert sent == [job_id]  # first re-send after 1x the window

    sent_ago(window, job_id, 100)  # that re-send was lost too: the next waits 2x the window
    reap_once(window, sent.append)
    assert sent == [job_id]
    sent_ago(window, job_id, 121)
    reap_once(window, sent.append)
    assert sent == [job_id, job_id]

    for _ in range(3):  # the doubling stops at 8x the window: a lost message is never given up
        sent_ago(window, job_id, 60 * 8 + 1)
        reap_once(window, sent.append)
    assert sent == [job_id] * 5
    with session_scope(window.resolved_database_url) as s:
        assert jobs.get_job(s, None, job_id).resends == 5


def test_a_fresh_send_restarts_the_resend_backoff(settings):
    window = settings.model_copy(update={"requeue_queued_after_seconds": 60})
    (job_id,) = queued_jobs_sent_ago(window, [61])
    reap_once(window, [].append)
    with session_scope(window.resolved_database_url) as s:
        assert jobs.get_job(s, None, job_id).resends == 1
        jobs.mark_enqueued(s, job_id)  # e.g. a restart sends it again
    sent_ago(window, job_id, 61)
    sent = []
    reap_once(window, sent.append)
    assert sent == [job_id]  # after 1x the window again, not 2x


def test_a_requeued_expired_lease_is_sent_once_in_its_pass(settings):
    window = settings.model_copy(update={"requeue_queued_after_seconds": 60})
    job_id = new_job(window, max_attempts=3)
    sent_ago(window, job_id, 1000)  # its first send long ago: not a reason to send it twice now
    with session_scope(window.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "dead-worker", 5)
        s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(lease_expires_at=time.time() - 1))
    sent = []
    report = reap_once(window, sent.append)
    assert report.requeued == [job_id] and report.resend == [] and sent == [job_id]
    reap_once(window, sent.append)
    assert sent == [job_id]  # the requeue's send starts its window


def test_a_job_resent_by_one_reaper_is_not_resent_by_another_within_the_window(settings):
    window = settings.model_copy(update={"requeue_queued_after_seconds": 60})
    (job_id,) = queued_jobs_sent_ago(window, [61])
    with session_scope(window.resolved_database_url) as first:
        assert jobs.reap(first, requeue_queued_after=60).resend == [job_id]
    with session_scope(window.resolved_database_url) as second:  # a second reaper right after
        assert jobs.reap(second, requeue_queued_after=60).resend == []
