"""Completion inference: observed points kept, inferred points fill gaps, unit normals, Chamfer."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from models.completion.complete import CompletionOptions, chamfer, complete, surface_coverage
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
