"""complete_scan: a raw partial scan completed in its own frame and units."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from models.completion.complete import CompletionOptions
from models.completion.scan import complete_scan
from models.errors import InvalidInput
from models.nets.completion import CompletionConfig, CompletionNetwork

SMALL = CompletionConfig(
    input_points=256, c1=16, c2=32, c3=32, latent=32, hidden=32, n_coarse=64, fold=4, fold_width=16
)


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return CompletionNetwork(SMALL).eval()


def _scan_mm() -> np.ndarray:
    p = np.random.default_rng(0).normal(size=(1500, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    p[:, 2] = np.abs(p[:, 2])
    return (p * 40.0 + np.array([500.0, -200.0, 30.0])).astype(np.float32)  # a 40 mm dome, offset


def test_complete_scan_returns_the_cloud_in_the_scans_frame_with_observed_points_exact(net):
    scan = _scan_mm()
    out = complete_scan(net, scan, CompletionOptions(n_output=600))
    assert out.points.shape[1] == 3 and len(out.points) <= 600
    kept = out.points[out.observed]
    d = np.linalg.norm(kept[:, None] - scan[None], axis=2).min(axis=1)
    assert d.max() < 1e-3  # observed points come back as the measured mm points
    assert np.allclose(np.linalg.norm(out.normals, axis=1), 1.0, atol=1e-4)
    assert out.gap > 0.1  # mm, not unit-sphere units (the dome's spacing is about 2 mm)


def test_complete_scan_is_deterministic(net):
    a, b = complete_scan(net, _scan_mm()), complete_scan(net, _scan_mm())
    assert np.array_equal(a.points, b.points)


def test_complete_scan_rejects_a_degenerate_scan(net):
    with pytest.raises(InvalidInput):
        complete_scan(net, np.zeros((0, 3), np.float32))
