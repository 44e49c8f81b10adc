"""Submission: the input is stored and the row committed before the task is sent; bad input is
refused before anything is stored; idempotency; pre-flight estimate.
"""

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


def test_preflight_without_scene_options_keeps_the_points_and_resolution_model(settings):
    plain = submit.preflight(points=1000, resolution=64, settings=settings)
    assert plain == submit.estimate_job(1000, 64, settings)
    assert plain.tiles is None and plain.kept_points == 1000


def _submit(settings, store, tmp_path, options, method="implicit-hoppe", n=20_000, name="scan.ply"):
    scan = staged(write_scan(tmp_path / name, n=n))  # a sphere r = 50 mm
    with session_scope(settings.resolved_database_url) as s:
        return submit.submit_job(
            s,
            store,
            lambda _: None,
            settings,
            tenant="acme",
            request=submit.JobRequest(method=method, options=options),
            scan=scan,
        )[0]


def test_submit_job_refused_for_one_pass_is_accepted_when_tiled(settings, store, tmp_path):
    # a 1.5 GiB worker: 512^3 cells in one pass (~2 GiB with the points) does not fit
    small = settings.model_copy(update={"worker_memory_bytes": 3 * 1024**3 // 2})
    with pytest.raises(ExceedsCapacity) as err:
        _submit(small, store, tmp_path, {"resolution": 512, "tiling": "off"}, n=200_000)
    assert "tile it" in str(err.value)
    # the same job in 64-cell tiles holds one block, three slabs of providers and the mesh
    job = _submit(small, store, tmp_path, {"resolution": 512, "tiling": "on"}, n=200_000, name="again.ply")
    tiles = job.estimate["tiles"]
    assert tiles["tiles"] > 1 and 0 < tiles["occupied_tiles"] < tiles["tiles"]  # the sphere's shell
    assert job.estimate["memory_bytes"] < small.worker_memory_bytes
    assert job.estimate["kept_points"] == 200_000


def test_preflight_refuses_tiles_finer_than_the_point_spacing(settings, store, tmp_path):
    # 300 points on a 100 mm ball: no 32 mm tile holds the 64 points a tile needs
    with pytest.raises(InvalidInput) as err:
        _submit(settings, store, tmp_path, {"tiling": "on", "detail": 0.5}, n=300)
    assert err.value.code == "invalid_option" and err.value.details["field"] == "detail"


def test_preflight_counts_only_the_points_inside_the_crop(settings, store, tmp_path):
    half = _submit(settings, store, tmp_path, {"crop": [0, -60, -60, 60, 60, 60]})  # the x > 0 half
    assert 9_000 < half.estimate["kept_points"] < 11_000
    assert half.estimate["basis"] == "parsed points inside the crop/roi"
    ball = _submit(settings, store, tmp_path, {"roi": [50, 0, 0, 20]}, name="ball.ply")
    assert ball.estimate["kept_points"] < 2_000


def test_preflight_refuses_a_crop_that_keeps_no_point_before_storing(settings, store, tmp_path):
    with pytest.raises(InvalidInput) as err:
        _submit(settings, store, tmp_path, {"crop": [1000, 1000, 1000, 1100, 1100, 1100]})
    assert err.value.code == "empty_region"
    with session_scope(settings.resolved_database_url) as s:
        assert jobs.active_jobs(s, "acme") == 0
    assert not [f for f in store.root.rglob("*") if f.is_file()]  # nothing stored


def test_preflight_refuses_a_tile_plan_over_the_tile_limit(settings, store, tmp_path):
    with pytest.raises(InvalidInput) as err:
        _submit(settings, store, tmp_path, {"tiling": "on", "detail": 0.01})  # 0.01 mm on a 100 mm ball
    assert err.value.code == "too_large" and err.value.details["plan"]["tiles"] > 20_000


def test_preflight_refuses_a_tiled_job_slower_than_the_task_limit(settings, store, tmp_path):
    quick = settings.model_copy(update={"task_time_limit": 60})
    with pytest.raises(ExceedsCapacity) as err:
        _submit(quick, store, tmp_path, {"tiling": "on", "detail": 0.25, "tile_cells": 32}, n=200_000)
    estimate = err.value.details["estimate"]
    assert estimate["seconds"] > 60 and estimate["tiles"]["occupied_tiles"] > 100
    assert "coarsen the detail" in str(err.value)


def test_estimate_of_an_unparsed_scan_uses_the_crop_extent(settings):
    # a 50 M point scan is not parsed before the 202: the crop's box bounds the tile plan
    options = {"crop": [0, 0, 0, 3000, 500, 500], "detail": 2.0}
    estimate = submit.estimate_job(50_000_000, 128, settings, method="implicit-hoppe", options=options)
    assert estimate.tiles is not None and estimate.tiles["blocks"][0] >= 3000 / 2.0 / 64
    assert estimate.kept_points == settings.max_points  # every point assumed inside, capped
    assert estimate.basis.startswith("the crop/roi extent")
    # a method without an occupancy field is never tiled: the dense model stays
    poisson = submit.estimate_job(50_000_000, 128, settings, method="poisson", options=options)
    assert poisson.tiles is None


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
