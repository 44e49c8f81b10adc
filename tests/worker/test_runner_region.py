"""The worker's ``load`` stage with a crop/roi ("applied right after loading, before
anything costly"): the region is cut from the scan as read (up to ``region_read_max_points``),
and only the points inside are capped at ``max_points``, so a crop of a dense scan sees the same
points in the service as in the CLI (``read_cloud(max_points=None)`` + ``apply_region``).
"""

from __future__ import annotations

import numpy as np
import pytest

from models.io import read_cloud, write_cloud
from models.scene.options import scene_options_from
from models.scene.region import apply_region
from models.structures import PointCloud
from tests.worker.helpers import standin_reconstruct
from worker import jobs
from worker.db import session_scope
from worker.runner import run_job

SCAN_POINTS = 20_000
#: 9% of the unit cube: about 1 800 of the scan's points, under the lowered cap
SMALL_CROP = [0.0, 0.0, 0.0, 0.3, 0.3, 1.0]
#: half of the cube: about 10 000 points, over the cap
LARGE_CROP = [0.0, 0.0, 0.0, 0.5, 1.0, 1.0]


@pytest.fixture
def scan(tmp_path, store):
    """A dense scan: ``SCAN_POINTS`` points uniform in the unit cube, metres, stored as the job's input."""
    points = np.random.default_rng(3).random((SCAN_POINTS, 3)).astype(np.float32)
    path = tmp_path / "dense.ply"
    write_cloud(PointCloud(points=points, units="m"), path, format="ply")
    store.put_file("inputs/d/dense.ply", path)
    return path


@pytest.fixture
def capped(settings):
    """A worker whose point cap (2 000) is a tenth of the scan, as 5 M is of a 50 M point scan."""
    return settings.model_copy(update={"max_points": 2_000})


def run_with(settings, store, options: dict):
    """Run one job with ``options`` through ``run_job``; returns (status, the cloud its
    reconstruction was given, the row).
    """
    with session_scope(settings.resolved_database_url) as s:
        job_id = jobs.create_job(
            s,
            tenant="acme",
            method="poisson",
            input_key="inputs/d/dense.ply",
            input_format="ply",
            options={"outputs": ["metrics"], **options},
        ).id
    seen = []

    def recording(cloud, options, progress):
        seen.append(cloud)
        return standin_reconstruct(cloud, options, progress)

    status = run_job(job_id, settings=settings, store=store, reconstruct=recording)
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.get_job(s, None, job_id)
    assert status == jobs.SUCCEEDED, (job.error_code, job.error_message)
    return seen[0], job


def cli_region(scan, options: dict) -> np.ndarray:
    """What the CLI's reconstruct hands on: every point read, then the region (service/cli.py)."""
    region = scene_options_from(options)
    kept, _ = apply_region(read_cloud(scan, max_points=None), region["crop"], region["roi"])
    return kept.points


def rows(points: np.ndarray) -> np.ndarray:
    return points[np.lexsort(points.T)]


def test_a_crop_of_a_dense_scan_keeps_the_clis_density(capped, store, scan):
    cloud, job = run_with(capped, store, {"crop": SMALL_CROP})
    expected = cli_region(scan, {"crop": SMALL_CROP})
    assert 1_500 < len(expected) < capped.max_points  # the crop holds fewer points than the cap
    # the same points as the CLI's, not the ~180 a 2 000-point read would leave inside the crop
    assert np.array_equal(rows(cloud.points), rows(expected))
    assert job.metrics["worker_region"] == {
        "rows_read": SCAN_POINTS,
        "read_subsampled_from": None,
        "points_read": SCAN_POINTS,
        "inside": len(expected),
        "kept": len(expected),
    }


def test_the_points_inside_a_region_are_capped_at_max_points(capped, store, scan):
    options = {"crop": LARGE_CROP, "roi": [0.25, 0.5, 0.5, 0.45]}
    cloud, job = run_with(capped, store, options)
    inside = cli_region(scan, options)
    assert len(inside) > capped.max_points and len(cloud) == capped.max_points
    # a subset of the region's points: the cap comes after the region, never before
    assert len(np.unique(np.concatenate([rows(inside), rows(cloud.points)]), axis=0)) == len(inside)
    assert job.metrics["worker_region"]["inside"] == len(inside)


def test_region_read_max_points_bounds_what_is_read_before_the_region(capped, store, scan):
    bounded = capped.model_copy(update={"region_read_max_points": 5_000})
    cloud, job = run_with(bounded, store, {"crop": SMALL_CROP})
    counts = job.metrics["worker_region"]
    assert counts["read_subsampled_from"] == SCAN_POINTS and counts["points_read"] == 5_000
    assert len(cloud) == counts["inside"] < len(cli_region(scan, {"crop": SMALL_CROP}))


def test_without_a_region_the_reader_caps_the_scan(capped, store, scan):
    cloud, job = run_with(capped, store, {})
    assert len(cloud) == capped.max_points and "worker_region" not in job.metrics


def test_a_region_that_misses_the_scan_fails_the_job_as_empty_region(capped, store, scan):
    with session_scope(capped.resolved_database_url) as s:
        job_id = jobs.create_job(
            s,
            tenant="acme",
            method="poisson",
            input_key="inputs/d/dense.ply",
            input_format="ply",
            options={"crop": [5.0, 5.0, 5.0, 6.0, 6.0, 6.0]},
        ).id
    assert run_job(job_id, settings=capped, store=store, reconstruct=standin_reconstruct) == jobs.FAILED
    with session_scope(capped.resolved_database_url) as s:
        assert jobs.get_job(s, None, job_id).error_code == "empty_region"
