"""run_job called directly: success publishes artifacts, duplicates are harmless, cancel stops at a
stage boundary, failures are typed on the row, a lost lease discards the attempt.
"""

from __future__ import annotations

import json
import time

import pytest
import trimesh
from sqlalchemy import update

from models.errors import ReconstructionFailed
from tests.worker.helpers import standin_reconstruct, write_scan
from worker import jobs
from worker.db import session_scope
from worker.outputs import jsonable
from worker.runner import run_job


@pytest.fixture
def job_id(settings, store, tmp_path):
    scan = write_scan(tmp_path / "scan.ply", n=500)
    store.put_file("inputs/j/scan.ply", scan)
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.create_job(
            s,
            tenant="acme",
            method="poisson",
            input_key="inputs/j/scan.ply",
            input_format="ply",
            options={"outputs": ["glb", "ply", "metrics"]},
            max_attempts=2,
            callback_url="http://example.invalid/hook",
        )
        return job.id


def row(settings, job_id):
    with session_scope(settings.resolved_database_url) as s:
        return jobs.get_job(s, None, job_id)


def test_run_job_success_publishes_loadable_glb_and_metrics(settings, store, job_id):
    hooks = []
    status = run_job(
        job_id, settings=settings, store=store, reconstruct=standin_reconstruct, send_webhook=hooks.append
    )
    job = row(settings, job_id)
    assert status == jobs.SUCCEEDED and job.status == jobs.SUCCEEDED and job.progress == 1.0
    assert set(job.artifacts) == {"mesh.glb", "mesh.ply", "metrics.json"}
    mesh = trimesh.load(store.local_path(job.artifacts["mesh.glb"]["key"]), force="mesh")
    assert len(mesh.faces) == 12
    metrics = json.loads(store.local_path(job.artifacts["metrics.json"]["key"]).read_text())
    assert metrics["metrics"]["points"] == 500 and metrics["metrics"]["nan"] is None
    assert hooks == [job_id] and job.lease_owner is None


def test_run_job_twice_is_idempotent(settings, store, job_id):
    run_job(job_id, settings=settings, store=store, reconstruct=standin_reconstruct)
    first = row(settings, job_id).artifacts
    assert run_job(job_id, settings=settings, store=store, reconstruct=standin_reconstruct) is None
    assert row(settings, job_id).artifacts == first and row(settings, job_id).attempts == 1


def test_run_job_cancel_stops_at_next_stage_boundary(settings, store, job_id):
    stages = []

    def reconstruct(cloud, options, progress):
        progress("normals", 0.0)
        with session_scope(settings.resolved_database_url) as s:
            jobs.request_cancel(s, "acme", job_id)
        stages.append("normals")
        progress("reconstruct", 0.0)
        stages.append("reconstruct")  # never reached
        return standin_reconstruct(cloud, options, progress)

    assert run_job(job_id, settings=settings, store=store, reconstruct=reconstruct) == jobs.CANCELLED
    job = row(settings, job_id)
    assert stages == ["normals"] and job.status == jobs.CANCELLED and job.artifacts == {}
    assert store.list(f"jobs/{job_id}") == []


def test_run_job_typed_failure_is_recorded_on_the_row(settings, store, job_id):
    def reconstruct(cloud, options, progress):
        raise ReconstructionFailed("poisson returned an empty mesh", code="empty_mesh", details={"n": 0})

    assert run_job(job_id, settings=settings, store=store, reconstruct=reconstruct) == jobs.FAILED
    job = row(settings, job_id)
    assert (job.error_code, job.error_message, job.error_details) == (
        "empty_mesh",
        "poisson returned an empty mesh",
        {"n": 0},
    )


def test_run_job_unexpected_exception_is_internal_error_with_stage(settings, store, job_id):
    def reconstruct(cloud, options, progress):
        progress("normals", 0.5)
        raise RuntimeError("kaboom")

    run_job(job_id, settings=settings, store=store, reconstruct=reconstruct)
    job = row(settings, job_id)
    assert job.error_code == "internal_error" and "kaboom" in job.error_message
    assert job.error_details == {"stage": "normals"}


def test_run_job_lease_lost_discards_the_attempt(settings, store, job_id):
    def reconstruct(cloud, options, progress):
        result = standin_reconstruct(cloud, options, progress)
        with session_scope(settings.resolved_database_url) as s:  # another worker took over the job
            s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(lease_owner="someone-else"))
        return result

    assert run_job(job_id, settings=settings, store=store, reconstruct=reconstruct) is None
    job = row(settings, job_id)
    assert job.status == jobs.RUNNING and job.artifacts == {} and store.list(f"jobs/{job_id}") == []


def test_run_job_bad_input_file_fails_with_reader_code(settings, store, job_id):
    store.put_bytes("inputs/j/scan.ply", b"ply\nformat ascii 1.0\nelement vertex 10\nend_header\n1 2\n")
    run_job(job_id, settings=settings, store=store, reconstruct=standin_reconstruct)
    job = row(settings, job_id)
    assert job.status == jobs.FAILED and job.error_code not in (None, "internal_error")


def test_run_job_real_pipeline_ball_pivoting(settings, store, job_id):
    with session_scope(settings.resolved_database_url) as s:
        s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(method="ball-pivoting"))
    assert run_job(job_id, settings=settings, store=store) == jobs.SUCCEEDED
    job = row(settings, job_id)
    mesh = trimesh.load(store.local_path(job.artifacts["mesh.glb"]["key"]), force="mesh")
    assert len(mesh.faces) > 100 and "reconstruct" in job.timings


def test_jsonable_converts_numpy_and_non_finite():
    import numpy as np

    assert jsonable({"a": np.float32(1.5), "b": np.arange(2), "c": float("inf"), 3: (1, 2)}) == {
        "a": 1.5,
        "b": [0, 1],
        "c": None,
        "3": [1, 2],
    }


def test_run_job_heartbeat_keeps_the_lease_through_a_long_gil_holding_stage(settings, store, job_id):
    import re

    short = settings.model_copy(update={"lease_seconds": 1.0})

    def reconstruct(cloud, options, progress):
        progress("reconstruct", 0.0)
        deadline = time.monotonic() + 2.5  # > 2 leases without a progress call, the GIL held in C
        while time.monotonic() < deadline:
            re.match(r"(a+)+$", "a" * 22 + "b")  # catastrophic backtracking: never releases the GIL
        with session_scope(settings.resolved_database_url) as s:
            assert jobs.claim_job(s, job_id, "intruder", 1.0) is None  # the lease is still live
        return standin_reconstruct(cloud, options, progress)

    assert run_job(job_id, settings=short, store=store, reconstruct=reconstruct) == jobs.SUCCEEDED
    assert row(settings, job_id).attempts == 1


def full_disk_for(store, monkeypatch, writes: int) -> None:
    """The store's next ``writes`` artifact writes fail as on a full disk; later ones succeed."""
    import errno

    real_put = store.put_file
    left = {"n": writes}

    def put_file(key, source, *, move=False):
        if left["n"] > 0:
            left["n"] -= 1
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_put(key, source, move=move)

    monkeypatch.setattr(store, "put_file", put_file)


def test_a_full_disk_hands_the_job_back_and_it_succeeds_once_space_returns(
    settings, store, job_id, monkeypatch
):
    full_disk_for(store, monkeypatch, writes=1)
    assert run_job(job_id, settings=settings, store=store, reconstruct=standin_reconstruct) is None
    job = row(settings, job_id)
    # queued again for the reaper to re-send, nothing of the attempt published or half-written
    assert job.status == jobs.QUEUED and job.attempts == 1 and job.lease_owner is None
    assert job.artifacts in (None, {}) and store.list(f"jobs/{job_id}/published") == []
    status = run_job(job_id, settings=settings, store=store, reconstruct=standin_reconstruct)
    job = row(settings, job_id)
    assert status == jobs.SUCCEEDED and job.attempts == 2 and "mesh.glb" in job.artifacts


def test_a_disk_that_stays_full_fails_the_job_typed_once_its_attempts_are_used(
    settings, store, job_id, monkeypatch
):
    full_disk_for(store, monkeypatch, writes=10)
    for _ in range(2):  # the fixture's job has max_attempts=2
        run_job(job_id, settings=settings, store=store, reconstruct=standin_reconstruct)
    job = row(settings, job_id)
    assert job.status == jobs.FAILED and job.error_code == "insufficient_storage"
    assert "storage refused a write" in job.error_message and "2 attempts" in job.error_message


def test_a_job_deleted_while_its_artifacts_are_written_leaves_no_file(settings, store, job_id, monkeypatch):
    from worker.artifacts import job_prefix

    real_publish = store.publish

    def publish_after_a_delete(source, dest):
        with session_scope(settings.resolved_database_url) as s:  # what DELETE /jobs/{id} does
            jobs.delete_job(s, "acme", job_id)
        store.delete_prefix(job_prefix(job_id))
        return real_publish(source, dest)

    monkeypatch.setattr(store, "publish", publish_after_a_delete)
    assert run_job(job_id, settings=settings, store=store, reconstruct=standin_reconstruct) is None
    assert store.list(job_prefix(job_id)) == []
