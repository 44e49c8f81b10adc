"""A retried attempt resumes after the last stage an earlier attempt completed (worker.stages):
the completed stages are not run again, their outputs are verified before reuse, and the result
is the same as an uninterrupted run's.
"""

from __future__ import annotations

import time

import pytest
from sqlalchemy import update

from tests.worker.helpers import standin_reconstruct, write_scan
from worker import jobs, outputs, runner, stages
from worker.db import session_scope
from worker.runner import run_job


class WorkerKilled(BaseException):
    """Not an Exception: nothing is recorded on the row, as when the worker is SIGKILLed."""


@pytest.fixture
def keep(settings):
    """Every stage's output kept, however fast (the default skips stages under 5 s)."""
    return settings.model_copy(update={"stage_cache_min_seconds": 0.0})


@pytest.fixture
def job_id(settings, store, tmp_path):
    store.put_file("inputs/j/scan.ply", write_scan(tmp_path / "scan.ply", n=400))
    with session_scope(settings.resolved_database_url) as s:
        return jobs.create_job(
            s,
            tenant="acme",
            method="poisson",
            input_key="inputs/j/scan.ply",
            input_format="ply",
            input_sha256="x" * 64,
            options={"outputs": ["glb", "stl", "metrics", "preview"]},
            max_attempts=3,
        ).id


def row(settings, job_id):
    with session_scope(settings.resolved_database_url) as s:
        return jobs.get_job(s, None, job_id)


def expire_lease(settings, job_id):
    with session_scope(settings.resolved_database_url) as s:
        s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(lease_expires_at=time.time() - 1))


class Calls:
    """Counts each stage's work and kills the worker once, right after stage ``after``."""

    def __init__(self, monkeypatch, store, after: str | None):
        self.counts = {"parse": 0, "reconstruct": 0, "export": 0, "publish": 0}
        self.after = after
        parse, export, publish = runner.read_cloud, outputs.export, store.publish

        def counted_parse(*args, **kwargs):
            self.counts["parse"] += 1
            return parse(*args, **kwargs)

        def counted_export(*args, **kwargs):
            self.counts["export"] += 1
            self._maybe_die("reconstruct")
            return export(*args, **kwargs)

        def counted_publish(*args, **kwargs):
            self.counts["publish"] += 1
            self._maybe_die("write")
            return publish(*args, **kwargs)

        monkeypatch.setattr(runner, "read_cloud", counted_parse)
        monkeypatch.setattr(outputs, "export", counted_export)
        monkeypatch.setattr(store, "publish", counted_publish)

    def _maybe_die(self, stage: str) -> None:
        if self.after == stage:
            self.after = None
            raise WorkerKilled(f"killed after stage {stage}")

    def reconstruct(self, cloud, options, progress):
        self.counts["reconstruct"] += 1
        self._maybe_die("load")
        return standin_reconstruct(cloud, options, progress)


def artifact_digests(job) -> dict:
    # metrics.json holds this run's timings; its metrics are compared separately
    return {name: a["sha256"] for name, a in job.artifacts.items() if name != "metrics.json"}


@pytest.mark.parametrize("after", stages.STAGES)
def test_retry_after_a_kill_skips_the_completed_stages_with_the_same_result(
    after, keep, store, job_id, monkeypatch
):
    calls = Calls(monkeypatch, store, after)
    with pytest.raises(WorkerKilled):
        run_job(job_id, settings=keep, store=store, reconstruct=calls.reconstruct)
    recorded = row(keep, job_id).checkpoints
    done = stages.STAGES[: stages.STAGES.index(after) + 1]
    assert set(recorded) == set(done)  # every completed stage is on the row, none after it
    expire_lease(keep, job_id)

    assert run_job(job_id, settings=keep, store=store, reconstruct=calls.reconstruct) == jobs.SUCCEEDED
    resumed = row(keep, job_id)
    assert calls.counts == {
        "parse": 1,  # the load stage always completed before the kill
        # each kill happens inside the first call of the stage after ``after``, which runs again
        "reconstruct": 2 if after == "load" else 1,
        "export": 2 if after == "reconstruct" else 1,
        "publish": 2 if after == "write" else 1,
    }
    assert resumed.attempts == 2 and resumed.timings["resumed_stages"] == list(done)
    assert resumed.checkpoints == {} and store.list(f"jobs/{job_id}/attempts") == []

    # the same job run from scratch (restart clears the checkpoints) gives the same files
    with session_scope(keep.resolved_database_url) as s:
        jobs.restart_job(s, "acme", job_id)
    assert run_job(job_id, settings=keep, store=store, reconstruct=standin_reconstruct) == jobs.SUCCEEDED
    fresh = row(keep, job_id)
    assert "resumed_stages" not in fresh.timings
    assert artifact_digests(fresh) == artifact_digests(resumed) and fresh.metrics == resumed.metrics
    # only the published set on the row is left in the store
    (published,) = {a["key"].rsplit("/", 1)[0] for a in fresh.artifacts.values()}
    assert published.startswith(f"jobs/{job_id}/published/")
    assert all(k.startswith(published + "/") for k in store.list(f"jobs/{job_id}"))


def test_a_damaged_checkpoint_is_not_reused(keep, store, job_id, monkeypatch):
    calls = Calls(monkeypatch, store, "reconstruct")
    with pytest.raises(WorkerKilled):
        run_job(job_id, settings=keep, store=store, reconstruct=calls.reconstruct)
    saved = row(keep, job_id).checkpoints["reconstruct"]["objects"]["result.npz"]["key"]
    store.put_bytes(saved, b"not the result any more")  # same key, other bytes: the digest differs
    expire_lease(keep, job_id)

    assert run_job(job_id, settings=keep, store=store, reconstruct=calls.reconstruct) == jobs.SUCCEEDED
    assert (calls.counts["parse"], calls.counts["reconstruct"]) == (1, 2)  # load reused, reconstruct redone
    assert row(keep, job_id).timings["resumed_stages"] == ["load"]


def test_a_checkpoint_of_other_options_is_not_reused(keep, store, job_id, monkeypatch):
    calls = Calls(monkeypatch, store, "load")
    with pytest.raises(WorkerKilled):
        run_job(job_id, settings=keep, store=store, reconstruct=calls.reconstruct)
    more_points = keep.model_copy(update={"max_points": keep.max_points - 1})  # the parse depends on it
    expire_lease(keep, job_id)

    assert run_job(job_id, settings=more_points, store=store, reconstruct=calls.reconstruct) == jobs.SUCCEEDED
    assert calls.counts["parse"] == 2 and "resumed_stages" not in row(keep, job_id).timings


def test_fast_stages_are_not_kept_by_default(settings, store, job_id, monkeypatch):
    calls = Calls(monkeypatch, store, "load")
    with pytest.raises(WorkerKilled):
        run_job(job_id, settings=settings, store=store, reconstruct=calls.reconstruct)
    assert row(settings, job_id).checkpoints == {}  # a 400-point parse is cheaper to redo than to store


def test_an_attempt_whose_job_the_reaper_ended_leaves_no_files(keep, store, job_id):
    """The attempt recorded its load stage, then the reaper failed the job (its lease expired while
    it computed): what it wrote before and after the reaper's pass is deleted when it ends.
    """
    from worker.main import reap_once

    def reconstruct(cloud, options, progress):
        with session_scope(keep.resolved_database_url) as s:
            s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(max_attempts=1))
        expire_lease(keep, job_id)
        assert reap_once(keep, [].append, store).failed == [job_id]
        assert store.list(f"jobs/{job_id}/attempts") == []  # the reaper took the recorded load stage
        return standin_reconstruct(cloud, options, progress)  # its result.npz is written after that

    assert run_job(job_id, settings=keep, store=store, reconstruct=reconstruct) is None
    job = row(keep, job_id)
    assert (job.status, job.error_code, job.checkpoints) == (jobs.FAILED, "attempts_exhausted", {})
    assert store.list(f"jobs/{job_id}") == []


def test_a_lost_attempt_keeps_the_stages_the_row_names_for_the_next_attempt(keep, store, job_id):
    def reconstruct(cloud, options, progress):
        expire_lease(keep, job_id)
        with session_scope(keep.resolved_database_url) as s:  # another worker re-claims the job
            assert jobs.claim_job(s, job_id, "next-worker", 60) is not None
        return standin_reconstruct(cloud, options, progress)

    assert run_job(job_id, settings=keep, store=store, reconstruct=reconstruct) is None
    job = row(keep, job_id)
    load = job.checkpoints["load"]["objects"]["cloud.npz"]["key"]
    assert job.lease_owner == "next-worker" and stages.verified(
        store, job.checkpoints["load"], job.checkpoints["load"]["fingerprint"]
    )
    assert {stages.attempt_of(k) for k in store.list(f"jobs/{job_id}/attempts")} == {stages.attempt_of(load)}


def test_the_clean_up_of_an_ended_run_spares_the_run_a_restart_began(settings, store, job_id):
    assert run_job(job_id, settings=settings, store=store, reconstruct=standin_reconstruct) == jobs.SUCCEEDED
    ended_run = f"jobs/{job_id}/attempts/001-finished-run"
    store.put_bytes(f"{ended_run}/write/mesh.glb", b"left by the ended run")
    with session_scope(settings.resolved_database_url) as s:
        jobs.restart_job(s, "acme", job_id)
        restarted = jobs.claim_job(s, job_id, "restarted-run", 60)
    live = runner.attempt_prefix(job_id, restarted.attempts, "restarted-run")
    store.put_bytes(f"{live}/load/cloud.npz", b"being written")

    assert runner.remove_abandoned_attempts(job_id, store, settings) == [ended_run]
    assert {stages.attempt_of(k) for k in store.list(f"jobs/{job_id}/attempts")} == {live}
