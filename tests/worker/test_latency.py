"""Job durations: a cumulative histogram in the job store, counted in the transaction that ends a job."""

from __future__ import annotations

import time

import pytest
from sqlalchemy import update

from tests.worker.test_jobs import expire_lease, make_job
from worker import jobs
from worker.db import session_scope
from worker.errors import LeaseLost
from worker.latency import JOB_DURATION_BUCKETS, duration_histograms, record_duration


def histograms(settings):
    with session_scope(settings.resolved_database_url) as s:
        return duration_histograms(s)


def submitted_ago(settings, job_id, seconds):
    with session_scope(settings.resolved_database_url) as s:
        s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(created_at=time.time() - seconds))


def test_every_terminal_state_starts_with_empty_buckets_up_to_inf(settings):
    found = histograms(settings)
    assert set(found) == {jobs.SUCCEEDED, jobs.FAILED, jobs.CANCELLED}
    for entry in found.values():
        assert [le for le, _ in entry["buckets"]] == [*map(repr, JOB_DURATION_BUCKETS), "+Inf"]
        assert all(count == 0 for _, count in entry["buckets"]) and entry["sum"] == 0.0


def test_a_finished_job_counts_in_every_bucket_its_duration_fits(settings):
    job_id = make_job(settings)
    submitted_ago(settings, job_id, 45.0)
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w1", 5)
        jobs.finish_job(s, job_id, "w1", jobs.SUCCEEDED)
    buckets = dict(histograms(settings)[jobs.SUCCEEDED]["buckets"])
    assert buckets["30.0"] == 0 and buckets["60.0"] == 1 and buckets["+Inf"] == 1
    assert 45.0 <= histograms(settings)[jobs.SUCCEEDED]["sum"] < 50.0


def test_a_lost_lease_counts_nothing(settings):
    job_id = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w1", 5)
    expire_lease(settings, job_id)
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, job_id, "w2", 5)
        with pytest.raises(LeaseLost):
            jobs.finish_job(s, job_id, "w1", jobs.SUCCEEDED)
        jobs.finish_job(s, job_id, "w2", jobs.SUCCEEDED)
    assert dict(histograms(settings)[jobs.SUCCEEDED]["buckets"])["+Inf"] == 1


def test_cancelled_and_reaped_jobs_count_and_deleting_a_job_keeps_its_count(settings):
    cancelled = make_job(settings)
    with session_scope(settings.resolved_database_url) as s:
        jobs.request_cancel(s, "acme", cancelled)
    exhausted = make_job(settings, max_attempts=1)
    with session_scope(settings.resolved_database_url) as s:
        jobs.claim_job(s, exhausted, "w1", 5)
    expire_lease(settings, exhausted)
    with session_scope(settings.resolved_database_url) as s:
        assert jobs.reap(s, requeue_queued_after=600).failed == [exhausted]
    found = histograms(settings)
    assert dict(found[jobs.CANCELLED]["buckets"])["1.0"] == 1
    assert dict(found[jobs.FAILED]["buckets"])["+Inf"] == 1
    with session_scope(settings.resolved_database_url) as s:
        s.execute(jobs.delete(jobs.Job).where(jobs.Job.id == cancelled))
    assert dict(histograms(settings)[jobs.CANCELLED]["buckets"])["+Inf"] == 1


def test_a_duration_of_a_missing_row_counts_nothing(settings):
    with session_scope(settings.resolved_database_url) as s:
        record_duration(s, jobs.SUCCEEDED, jobs._age("no-such-job", time.time()))
    entry = histograms(settings)[jobs.SUCCEEDED]
    assert dict(entry["buckets"])["+Inf"] == 0 and entry["sum"] == 0.0
