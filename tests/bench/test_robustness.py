"""bench.robustness.perturb: each axis does what the curves are labelled with."""

from __future__ import annotations

import numpy as np
import pytest

from bench.robustness import CUT_DIRECTION, perturb
from models.structures import PointCloud


@pytest.fixture
def cloud() -> PointCloud:
    pts = np.random.default_rng(0).uniform(-1, 1, size=(20_000, 3)).astype(np.float32)
    return PointCloud(points=pts, units="mm", scan_index=np.zeros(len(pts), np.int32))


def _diag(c: PointCloud) -> float:
    return float(np.linalg.norm(c.points.max(axis=0) - c.points.min(axis=0)))


def test_perturb_level_zero_returns_the_cloud_unchanged(cloud: PointCloud):
    for axis in ("noise", "outliers", "missing"):
        assert perturb(cloud, axis, 0.0, seed=0) is cloud


def test_perturb_noise_has_sigma_as_share_of_diagonal(cloud: PointCloud):
    out = perturb(cloud, "noise", 0.01, seed=0)
    std = float((out.points.astype(np.float64) - cloud.points).std())
    assert abs(std - 0.01 * _diag(cloud)) / (0.01 * _diag(cloud)) < 0.05


def test_perturb_outliers_make_up_the_share_of_the_final_cloud(cloud: PointCloud):
    out = perturb(cloud, "outliers", 0.2, seed=0)
    assert abs((len(out) - len(cloud)) / len(out) - 0.2) < 1e-3
    assert len(out.scan_index) == len(out)


def test_perturb_missing_cuts_away_one_side(cloud: PointCloud):
    out = perturb(cloud, "missing", 0.3, seed=0)
    assert abs(1 - len(out) / len(cloud) - 0.3) < 0.01
    kept_max = float((out.points @ CUT_DIRECTION).max())
    removed = np.setdiff1d(
        np.arange(len(cloud)), np.flatnonzero(np.isin(cloud.points[:, 0], out.points[:, 0]))
    )
    assert float((cloud.points[removed] @ CUT_DIRECTION).min()) >= kept_max
