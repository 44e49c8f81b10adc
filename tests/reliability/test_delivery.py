"""Duplicate delivery and the poison job against real workers (issue: at-least-once delivery,
exactly one recorded result; a job that kills its worker every time ends failed, no loop).
"""

from __future__ import annotations

import time

import pytest

from tests.reliability.harness import chaos_stack, scan_bytes, submit
from tests.reliability.standin_worker import POISON_POINTS
from worker.celery_app import create_celery_app, task_sender
from worker.settings import Settings

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(300)]


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    with chaos_stack(tmp_path_factory.mktemp("delivery"), workers=2, task_seconds=2.0) as s:
        try:
            yield s
        except BaseException:
            print(s.log_tail())
            raise


def broker_sender(stack):
    """Sends ``c2r3d.reconstruct(job_id)`` straight to the stack's broker, as a duplicate delivery would."""
    env = stack.env
    settings = Settings(
        broker_url=env["C2R3D_BROKER_URL"],
        gpu_queue=env["C2R3D_GPU_QUEUE"],
        cpu_queue=env["C2R3D_CPU_QUEUE"],
        database_url=env["C2R3D_DATABASE_URL"],
    )
    return task_sender(create_celery_app(settings), settings)


def attempt_dirs(stack, job_id: str) -> list[str]:
    """The job's attempt (scratch) folders left in the store."""
    root = stack.data_dir / "artifacts" / "jobs" / job_id / "attempts"
    return sorted(p.name for p in root.iterdir()) if root.exists() else []


def settled_attempts(stack, job_id: str, timeout: float = 15.0) -> list[str]:
    """``attempt_dirs`` once they are gone, or what is left after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while (left := attempt_dirs(stack, job_id)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left


def settled_published(stack, job_id: str, timeout: float = 15.0) -> list[str]:
    """``published_sets`` once they are gone, or what is left after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while (left := published_sets(stack, job_id)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return left


def published_sets(stack, job_id: str) -> list[str]:
    """The job's published artifact sets (``jobs/<id>/published/<n>-<owner>``, since 8c8430b)."""
    root = stack.data_dir / "artifacts" / "jobs" / job_id / "published"
    return sorted(p.name for p in root.iterdir()) if root.exists() else []


def test_duplicate_delivery_records_one_result(stack):
    send = broker_sender(stack)
    with stack.client() as c:
        r = submit(c, scan_bytes(400, seed=1))
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
        send(job_id)  # two more deliveries of the same job while the first may be running
        send(job_id)
        job = stack.wait(job_id, timeout=120, client=c)
        assert job["status"] == "succeeded" and job["attempts"] == 1, job
        # the worker cleans the attempt folders right AFTER it records the result: wait, bounded
        assert settled_attempts(stack, job_id) == []
        assert len(published_sets(stack, job_id)) == 1
        first = c.get(f"/jobs/{job_id}/artifacts/mesh.glb")
        send(job_id)  # a late duplicate after the result is recorded
        time.sleep(4)
        again = c.get(f"/jobs/{job_id}").json()
        assert again["status"] == "succeeded" and again["attempts"] == 1
        assert again["finished_at"] == job["finished_at"]
        assert c.get(f"/jobs/{job_id}/artifacts/mesh.glb").headers["etag"] == first.headers["etag"]
        assert len(published_sets(stack, job_id)) == 1 and settled_attempts(stack, job_id) == []


def test_poison_job_fails_after_the_attempt_cap_without_looping(stack):
    with stack.client() as c:
        r = submit(c, scan_bytes(POISON_POINTS, seed=2))
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
        started = time.monotonic()
        job = stack.wait(job_id, statuses=("failed", "succeeded", "cancelled"), timeout=150, client=c)
        took = time.monotonic() - started
        assert job["status"] == "failed" and job["error"]["code"] == "attempts_exhausted", job
        assert job["attempts"] == 3, job
        time.sleep(3 * (3 + 1))  # three more lease + reaper periods: nothing may pick it up again
        later = c.get(f"/jobs/{job_id}").json()
        assert (later["status"], later["attempts"], later["finished_at"]) == ("failed", 3, job["finished_at"])
        assert settled_attempts(stack, job_id) == [] and settled_published(stack, job_id) == []
        healthy = submit(c, scan_bytes(400, seed=3))  # the workers still serve other jobs
        assert stack.wait(healthy.json()["id"], timeout=120, client=c)["status"] == "succeeded"
    print(f"poison job failed after {took:.1f} s")


def test_cancel_during_run_ends_the_job_within_a_heartbeat(stack):
    with stack.client() as c:
        r = submit(c, scan_bytes(400, seed=4))
        job_id = r.json()["id"]
        stack.wait(job_id, statuses=("running",), timeout=120, client=c)
        time.sleep(0.3)  # inside the stand-in's 2 s reconstruct stage
        started = time.monotonic()
        assert c.post(f"/jobs/{job_id}/cancel").status_code == 200
        job = stack.wait(job_id, timeout=30, client=c)
        took = time.monotonic() - started
        assert job["status"] == "cancelled" and job["error"]["code"] == "cancelled", job
        assert took < 3 + 2, took  # one lease period (3 s; the heartbeat beats every 1 s) plus slack
        assert settled_attempts(stack, job_id) == [] and settled_published(stack, job_id) == []
    print(f"running job cancelled after {took:.2f} s")
