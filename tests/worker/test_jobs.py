"""The job store's state machine, leases, reaper, idempotency and tenant scoping (SQLite and PostgreSQL)."""

from __future__ import annotations

import time

import pytest
from sqlalchemy import update

from worker import jobs
from worker.db import session_scope
from worker.errors import (
    BatchNotFound,
    IdempotencyConflict,
    JobNotFound,
    JobStateConflict,
    LeaseLost,
    UploadNotFound,
)


def make_job(settings, tenant="acme", **fields):
    with session_scope(settings.resolved_database_url) as s:
        defaults = dict(
            tenant=tenant,
            method="poisson",
            input_key="inputs/x/scan.ply",
            input_format="ply",
            max_attempts=settings.max_attempts,
        )
        return jobs.create_job(s, **{**defaults, **fields}).id


def load(settings, job_id):
    with session_scope(settings.resolved_database_url) as s:
        return jobs.get_job(s, None, job_id)


def expire_lease(settings, job_id):
    with session_scope(settings.resolved_database_url) as s:
        s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(lease_expires_at=time.time() - 1))


def test_transitions_terminal_states_only_restart():
    for terminal in jobs.TERMINAL:
        assert jobs.TRANSITIONS[terminal] == {jobs.QUEUED}
    assert jobs.sources_of(jobs.RUNNING) == {jobs.QUEUED}


def test_claim_job_queued_becomes_running_with_lease(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.claim_job(s, job_id, "w1", 5)
    assert job.status == jobs.RUNNING and job.lease_owner == "w1" and job.attempts == 1
    assert job.lease_expires_at > time.time()


def test_claim_job_live_lease_second_claim_gets_nothing(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        assert jobs.claim_job(s, job_id, "w1", 5) is not None
        assert jobs.claim_job(s, job_id, "w2", 5) is None
    assert load(settings, job_id).lease_owner == "w1"


def test_claim_job_expired_lease_is_reclaimed_and_old_owner_cannot_finish(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w1", 5)
    expire_lease(settings, job_id)
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.claim_job(s, job_id, "w2", 5)
        assert job.attempts == 2 and job.lease_owner == "w2"
        with pytest.raises(LeaseLost):
            jobs.finish_job(s, job_id, "w1", jobs.SUCCEEDED)
        with pytest.raises(LeaseLost):
            jobs.renew_lease(s, job_id, "w1", 5)
        jobs.finish_job(s, job_id, "w2", jobs.SUCCEEDED)
    assert load(settings, job_id).status == jobs.SUCCEEDED


def test_claim_job_attempts_exhausted_returns_none(settings):
    job_id = make_job(settings)  # max_attempts = 2
    for owner in ("w1", "w2"):
        with session_scope(settings.resolved_database_url) as s:
            assert jobs.claim_job(s, job_id, owner, 5) is not None
        expire_lease(settings, job_id)
    with session_scope(settings.resolved_database_url) as s:
        assert jobs.claim_job(s, job_id, "w3", 5) is None


def test_claim_job_finished_job_is_not_claimed(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w1", 5)
        jobs.finish_job(s, job_id, "w1", jobs.FAILED, error_code="x")
        assert jobs.claim_job(s, job_id, "w2", 5) is None


def test_request_cancel_queued_is_cancelled_at_once(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.request_cancel(s, "acme", job_id)
        assert job.status == jobs.CANCELLED
        assert jobs.claim_job(s, job_id, "w1", 5) is None


def test_request_cancel_running_sets_flag_seen_by_renew(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w1", 5)
        assert jobs.renew_lease(s, job_id, "w1", 5) is False
        job = jobs.request_cancel(s, "acme", job_id)
        assert job.status == jobs.RUNNING and job.cancel_requested
        assert jobs.renew_lease(s, job_id, "w1", 5) is True


def test_request_cancel_finished_job_conflicts(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        jobs.request_cancel(s, "acme", job_id)
        with pytest.raises(JobStateConflict):
            jobs.request_cancel(s, "acme", job_id)


def test_restart_job_terminal_returns_to_queued_with_new_options(settings):
    job_id = make_job(settings, options={"resolution": 64})
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w1", 5)
        jobs.finish_job(s, job_id, "w1", jobs.FAILED, error_code="boom")
        job = jobs.restart_job(s, "acme", job_id, {"resolution": 32})
    assert job.status == jobs.QUEUED and job.attempts == 0 and job.error_code is None
    assert job.options == {"resolution": 32}


def test_restart_job_running_conflicts(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w1", 5)
        with pytest.raises(JobStateConflict):
            jobs.restart_job(s, "acme", job_id)


def test_get_job_other_tenant_raises_not_found(settings):
    job_id = make_job(settings, tenant="acme")
    with session_scope(settings.resolved_database_url) as s:
        assert jobs.get_job(s, "acme", job_id).id == job_id
        with pytest.raises(JobNotFound):
            jobs.get_job(s, "globex", job_id)
        with pytest.raises(JobNotFound):
            jobs.delete_job(s, "globex", job_id)


def test_list_jobs_filters_and_cursor_pages_cover_all_once(settings):
    ids = [make_job(settings, meta={"asset_id": f"A{i % 2}"}) for i in range(5)]
    make_job(settings, tenant="globex")
    with session_scope(settings.resolved_database_url) as s:
        seen, cursor = [], None
        while True:
            page, cursor = jobs.list_jobs(s, "acme", limit=2, cursor=cursor)
            seen += [j.id for j in page]
            if cursor is None:
                break
        assert seen == ids[::-1]
        a0, _ = jobs.list_jobs(s, "acme", meta={"asset_id": "A0"})
        assert sorted(j.id for j in a0) == sorted(ids[0::2])
        queued, _ = jobs.list_jobs(s, "acme", status="succeeded")
        assert queued == []


def test_reap_requeues_expired_lease_then_fails_when_attempts_exhausted(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w1", 5)
    expire_lease(settings, job_id)
    with session_scope(settings.resolved_database_url) as s:
        report = jobs.reap(s, requeue_queued_after=600)
    assert report.requeued == [job_id] and load(settings, job_id).status == jobs.QUEUED
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w2", 5)
    expire_lease(settings, job_id)
    with session_scope(settings.resolved_database_url) as s:
        report = jobs.reap(s, requeue_queued_after=600)
    job = load(settings, job_id)
    assert report.failed == [job_id] and job.status == jobs.FAILED and job.error_code == "attempts_exhausted"


def test_reap_live_lease_is_left_alone(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w1", 5)
        report = jobs.reap(s, requeue_queued_after=600)
    assert report.requeued == report.failed == [] and load(settings, job_id).status == jobs.RUNNING


def test_reap_resends_jobs_queued_too_long(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        jobs.mark_enqueued(s, job_id)
        s.commit()
        assert jobs.reap(s, requeue_queued_after=600).resend == []
        assert jobs.reap(s, requeue_queued_after=-1).resend == [job_id]


def test_check_idempotency_same_hash_returns_record_other_hash_conflicts(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        assert jobs.check_idempotency(s, "acme", "k1", "h1") is None
        jobs.save_idempotency(s, "acme", "k1", "h1", "job", job_id)
        s.commit()
        assert jobs.check_idempotency(s, "acme", "k1", "h1").resource_id == job_id
        with pytest.raises(IdempotencyConflict):
            jobs.check_idempotency(s, "acme", "k1", "h2")
        assert jobs.check_idempotency(s, "globex", "k1", "h2") is None  # keys are per tenant


def test_counts_by_status_covers_every_state(settings):
    make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        counts = jobs.counts_by_status(s)
    assert set(counts) == set(jobs.STATUSES) and counts["queued"] == 1


def test_an_id_with_a_nul_is_not_found_without_asking_the_store(settings):
    with session_scope(settings.resolved_database_url) as s:
        with pytest.raises(JobNotFound):
            jobs.get_job(s, "acme", "ab\x00cd")
        with pytest.raises(UploadNotFound):
            jobs.get_upload(s, "acme", "ab\x00cd")
        with pytest.raises(BatchNotFound):
            jobs.get_batch(s, "acme", "ab\x00cd")
