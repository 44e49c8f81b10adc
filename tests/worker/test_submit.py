"""Submission: the input is stored and the row committed before the task is sent; bad input is
refused before anything is stored; idempotency; pre-flight estimate."""

from __future__ import annotations

import hashlib

import pytest

from models.errors import InvalidInput, UnknownComponent
from tests.worker.helpers import write_scan
from worker import jobs, submit
from worker.db import session_scope
from worker.errors import ExceedsCapacity, IdempotencyConflict, RateLimited


def staged(path):
    data = path.read_bytes()
    return submit.StagedFile(
        filename=path.name, size=len(data), sha256=hashlib.sha256(data).hexdigest(), path=path
    )


@pytest.fixture
def scan(tmp_path):
    return staged(write_scan(tmp_path / "incoming-scan.ply", n=300))


def test_submit_job_input_and_row_are_durable_before_the_task_is_sent(settings, store, scan):
    seen = []

    def send(job_id):
        with session_scope(settings.resolved_database_url) as other:  # a separate connection sees it
            job = jobs.get_job(other, None, job_id)
            seen.append((job.status, store.exists(job.input_key)))

    with session_scope(settings.resolved_database_url) as s:
        job, created = submit.submit_job(
            s, store, send, settings, tenant="acme", request=submit.JobRequest(method="poisson"), scan=scan
        )
    assert created and seen == [(jobs.QUEUED, True)]
    assert job.input_format == "ply" and job.estimate["points"] == 300 and job.estimate["parsed"]
    assert not scan.path.exists()  # moved into the store


def test_submit_job_unrecognised_file_is_refused_and_nothing_stored(settings, store, tmp_path):
    bad = tmp_path / "notes.txt"
    bad.write_bytes(b"\x00\x01\x02 definitely not a scan \xff" * 10)
    sent = []
    with session_scope(settings.resolved_database_url) as s, pytest.raises(InvalidInput) as err:
        submit.submit_job(
            s,
            store,
            sent.append,
            settings,
            tenant="acme",
            request=submit.JobRequest(method="poisson"),
            scan=staged(bad),
        )
    assert err.value.code in {"unrecognised_format", "unsupported_format", "corrupt_file"}
    assert sent == [] and store.list("inputs") == []
    with session_scope(settings.resolved_database_url) as s:
        assert jobs.counts_by_status(s)["queued"] == 0


def test_submit_job_unknown_method_is_refused(settings, store, scan):
    with session_scope(settings.resolved_database_url) as s, pytest.raises(UnknownComponent):
        submit.submit_job(
            s,
            store,
            lambda _: None,
            settings,
            tenant="acme",
            request=submit.JobRequest(method="magic"),
            scan=scan,
        )


def test_submit_job_same_idempotency_key_and_body_returns_the_same_job(settings, store, tmp_path):
    sent = []
    first_scan = staged(write_scan(tmp_path / "a.ply", n=300))
    with session_scope(settings.resolved_database_url) as s:
        first, created = submit.submit_job(
            s,
            store,
            sent.append,
            settings,
            tenant="acme",
            request=submit.JobRequest(method="poisson"),
            scan=first_scan,
            idempotency_key="k-1",
        )
    again = staged(write_scan(tmp_path / "a.ply", n=300))
    with session_scope(settings.resolved_database_url) as s:
        second, created_again = submit.submit_job(
            s,
            store,
            sent.append,
            settings,
            tenant="acme",
            request=submit.JobRequest(method="poisson"),
            scan=again,
            idempotency_key="k-1",
        )
        assert (created, created_again, second.id, sent) == (True, False, first.id, [first.id])
        other = staged(write_scan(tmp_path / "b.ply", n=300, seed=1))
        with pytest.raises(IdempotencyConflict):
            submit.submit_job(
                s,
                store,
                sent.append,
                settings,
                tenant="acme",
                request=submit.JobRequest(method="poisson"),
                scan=other,
                idempotency_key="k-1",
            )


def test_submit_job_broker_down_still_accepts_and_reaper_resends(settings, store, scan):
    def broken(job_id):
        raise ConnectionError("broker down")

    with session_scope(settings.resolved_database_url) as s:
        job, _ = submit.submit_job(
            s, store, broken, settings, tenant="acme", request=submit.JobRequest(method="poisson"), scan=scan
        )
        assert jobs.get_job(s, None, job.id).enqueued_at is None
        assert jobs.reap(s, requeue_queued_after=-1).resend == [job.id]


def test_preflight_refuses_a_job_that_cannot_fit(settings):
    with pytest.raises(ExceedsCapacity) as err:
        submit.preflight(
            points=5_000_000,
            resolution=512,
            settings=settings.model_copy(update={"worker_memory_bytes": 1024**3}),
        )
    assert err.value.details["estimate"]["memory_bytes"] > 1024**3
    assert submit.preflight(points=1000, resolution=64, settings=settings).memory_bytes < 1024**3


def test_submit_job_active_cap_answers_rate_limited(settings, store, tmp_path):
    capped = settings.model_copy(update={"max_active_jobs_per_tenant": 1})
    with session_scope(settings.resolved_database_url) as s:
        submit.submit_job(
            s,
            store,
            lambda _: None,
            capped,
            tenant="acme",
            request=submit.JobRequest(method="poisson"),
            scan=staged(write_scan(tmp_path / "a.ply", n=300)),
        )
        with pytest.raises(RateLimited) as err:
            submit.submit_job(
                s,
                store,
                lambda _: None,
                capped,
                tenant="acme",
                request=submit.JobRequest(method="poisson"),
                scan=staged(write_scan(tmp_path / "b.ply", n=300)),
            )
    assert err.value.retry_after > 0 and err.value.code == "too_many_active_jobs"


def test_submit_batch_one_bad_file_refuses_the_whole_batch(settings, store, tmp_path):
    good = staged(write_scan(tmp_path / "a.ply", n=300))
    bad_path = tmp_path / "b.ply"
    bad_path.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nend_header\n")
    request = submit.JobRequest(method="poisson")
    with session_scope(settings.resolved_database_url) as s, pytest.raises(InvalidInput) as err:
        submit.submit_batch(
            s,
            store,
            lambda _: None,
            settings,
            tenant="acme",
            items=[(request, good), (request, staged(bad_path))],
            meta={},
        )
    assert err.value.details["item"] == 1 and store.list("inputs") == []


def test_submit_batch_creates_one_job_per_scan(settings, store, tmp_path):
    sent = []
    items = [
        (submit.JobRequest(method="poisson"), staged(write_scan(tmp_path / f"{i}.ply", n=300, seed=i)))
        for i in range(3)
    ]
    with session_scope(settings.resolved_database_url) as s:
        batch, _ = submit.submit_batch(
            s, store, sent.append, settings, tenant="acme", items=items, meta={"shift": "late"}
        )
        assert [j.id for j in jobs.batch_jobs(s, batch.id)] == sent and len(sent) == 3
