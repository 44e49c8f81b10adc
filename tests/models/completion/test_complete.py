"""Completion inference: observed points kept, inferred points fill gaps, unit normals, Chamfer."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from models.completion.complete import (
    CompletionOptions,
    adaptive_count,
    chamfer,
    complete,
    outlier_mask,
    surface_coverage,
    surface_density,
    use_completion,
)
from models.nets.completion import CompletionConfig, CompletionNetwork

SMALL = CompletionConfig(
    input_points=256, c1=16, c2=32, c3=32, latent=32, hidden=32, n_coarse=64, fold=4, fold_width=16
)


def _hemisphere(n: int, seed: int = 0) -> np.ndarray:
    p = np.random.default_rng(seed).normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    p[:, 2] = np.abs(p[:, 2])
    return p.astype(np.float32)


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return CompletionNetwork(SMALL).eval()


def test_complete_keeps_every_observed_point_when_input_is_small(net):
    obs = _hemisphere(200)
    out = complete(net, obs, CompletionOptions(n_output=400))
    kept = out.points[out.observed]
    assert out.n_observed == 200
    assert {tuple(p) for p in obs} == {tuple(p) for p in kept}


def test_complete_observed_points_are_exact_input_points_when_input_is_large(net):
    obs = _hemisphere(3000)
    out = complete(net, obs, CompletionOptions(n_output=400))
    inputs = {tuple(p) for p in obs}
    assert out.n_observed == SMALL.input_points
    assert all(tuple(p) in inputs for p in out.points[out.observed])


def test_complete_output_size_and_unit_normals(net):
    out = complete(net, _hemisphere(500), CompletionOptions(n_output=300))
    assert len(out.points) <= 300 and out.points.shape[1] == 3 and out.normals.shape == out.points.shape
    assert np.allclose(np.linalg.norm(out.normals, axis=1), 1.0, atol=1e-4)
    assert out.predicted.shape == (SMALL.n_fine, 3)


def test_complete_inferred_points_are_away_from_observed_ones(net):
    obs = _hemisphere(500)
    out = complete(net, obs, CompletionOptions(n_output=2000))
    inferred = out.points[~out.observed]
    if len(inferred):
        d = np.linalg.norm(inferred[:, None] - obs[None], axis=2).min(axis=1)
        assert (d > out.gap).all()
    assert 0.0 <= out.coverage <= 1.0


def test_complete_is_deterministic(net):
    obs = _hemisphere(1000)
    a, b = complete(net, obs, seed=3), complete(net, obs, seed=3)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.normals, b.normals)


def test_complete_rejects_bad_shape(net):
    with pytest.raises(ValueError):
        complete(net, np.zeros((10, 2), np.float32))


def test_chamfer_zero_for_same_set_and_positive_otherwise():
    a = _hemisphere(300)
    assert chamfer(a, a[::-1])["cd_l1"] == 0.0
    b = a + np.float32(0.1)
    c = chamfer(a, b)
    assert c["cd_l1"] > 0 and c["cd_l2"] > 0


def test_surface_coverage_of_hemisphere_is_about_half():
    full = _hemisphere(4000, 1)
    full[::2, 2] *= -1
    cov = surface_coverage(full, _hemisphere(4000, 2), tau=0.1)
    assert 0.4 < cov < 0.65


def _plane(side: int, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """A side x side grid on z = 0 with spacing 1 / side, plus Gaussian z noise."""
    g = (
        np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1).reshape(-1, 2) + 0.5
    ) / side
    z = np.random.default_rng(seed).normal(scale=noise, size=len(g)) if noise else np.zeros(len(g))
    return np.column_stack([g, z]).astype(np.float32)


def test_outlier_mask_drops_far_points_and_keeps_the_surface():
    surface = _hemisphere(2000)
    far = np.random.default_rng(1).uniform(-1, 1, size=(30, 3)).astype(np.float32) * 3 + np.float32(4)
    keep = outlier_mask(np.concatenate([surface, far]), k=8, factor=3.0)
    assert not keep[2000:].any()
    assert keep[:2000].mean() > 0.99


def test_outlier_mask_keeps_everything_when_disabled():
    assert outlier_mask(_hemisphere(100), k=8, factor=None).all()


def test_complete_leaves_filtered_outliers_out_of_the_observed_points(net):
    surface = _hemisphere(1500)
    # scattered returns far off the surface (a cluster as dense as the surface is not an outlier)
    far = np.random.default_rng(2).uniform(-3, 3, size=(200, 3)).astype(np.float32)
    far = far[np.linalg.norm(far, axis=1) > 2][:20]
    out = complete(net, np.concatenate([surface, far]), CompletionOptions(n_output=2000))
    assert out.outliers >= 20
    kept = out.points[out.observed]
    assert np.linalg.norm(kept, axis=1).max() < 1.01  # every observed point is on the hemisphere
    unfiltered = complete(net, np.concatenate([surface, far]), CompletionOptions(outlier_factor=None))
    assert unfiltered.outliers == 0 and np.linalg.norm(unfiltered.points, axis=1).max() > 2


def test_surface_density_of_a_grid_is_one_over_its_cell_area():
    rho = surface_density(_plane(50), k=8)
    assert 0.7 * 50**2 < rho < 1.4 * 50**2


def test_adaptive_count_follows_the_scans_density_and_stays_in_range():
    options = CompletionOptions(density="adaptive", min_output=100, max_output=10_000)
    predicted = _plane(40)
    sparse = adaptive_count(predicted, _plane(30)[::2], options)
    dense = adaptive_count(predicted, _plane(60), options)
    assert sparse < dense
    assert 0.7 * 3600 < dense < 1.4 * 3600  # the whole (unit) square at the dense scan's spacing
    assert adaptive_count(predicted, _plane(200), options) == 10_000
    assert adaptive_count(predicted, _plane(5), options) == 100


def test_adaptive_completion_sizes_the_cloud_and_respects_its_cap(net):
    dense = _hemisphere(6000)
    fixed = complete(net, dense, CompletionOptions(n_output=300))
    adaptive = complete(net, dense, CompletionOptions(density="adaptive", min_output=300, max_output=700))
    assert len(fixed.points) <= 300 and fixed.passes == 1
    assert 300 <= len(adaptive.points) <= 700 and adaptive.target <= 700
    assert adaptive.passes > 1 and len(adaptive.predicted) == adaptive.passes * SMALL.n_fine
    assert np.allclose(np.linalg.norm(adaptive.normals, axis=1), 1.0, atol=1e-4)
    assert {tuple(p) for p in adaptive.points[adaptive.observed]} <= {tuple(p) for p in dense}


def test_complete_rejects_unknown_density(net):
    with pytest.raises(ValueError):
        complete(net, _hemisphere(300), CompletionOptions(density="dense"))


def test_use_completion_needs_low_coverage_and_low_noise(net):
    out = complete(net, _hemisphere(500))
    low = dataclasses.replace(out, coverage=0.5, noise=0.1)
    assert use_completion(low, CompletionOptions(auto_coverage=0.9, auto_noise=0.35))
    assert not use_completion(dataclasses.replace(low, coverage=0.95), CompletionOptions(auto_coverage=0.9))
    assert not use_completion(dataclasses.replace(low, noise=0.5), CompletionOptions(auto_noise=0.35))
    assert use_completion(dataclasses.replace(low, noise=5.0), CompletionOptions(auto_noise=None))
