"""The grid prior as a method: the unseen bias and where a release's value comes from."""

import json

import numpy as np
import torch

from models.nets.grid_method import GridPriorField, release_unseen_bias, unseen_ramp
from models.nets.grid_prior import GridPriorConfig, GridPriorNet
from models.nets.weights import GRID_RELEASES

from .conftest import sphere_points

SMALL = GridPriorConfig(resolution=16, widths=(4, 8, 8), hidden=16)


def test_unseen_ramp_is_zero_near_the_scan_and_one_from_three_cells():
    assert np.allclose(unseen_ramp(np.array([0.0, 1.0, 2.0, 3.0, 9.0])), [0.0, 0.0, 0.5, 1.0, 1.0])


def test_unseen_bias_lowers_the_logits_far_from_the_scan_only():
    torch.manual_seed(0)
    net = GridPriorNet(SMALL).eval()
    points = (sphere_points(2000, 0) * 0.3).astype(np.float32)
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    near, far = points[:5] * 1.001, np.array([[0.9, 0.9, 0.0], [-0.9, 0.0, 0.9]], np.float32)
    plain = GridPriorField(net, points, normals)
    biased = GridPriorField(net, points, normals, unseen_bias=2.0)
    assert np.allclose(biased.logits(near), plain.logits(near), atol=1e-6)
    assert np.allclose(biased.logits(far), plain.logits(far) - 2.0, atol=1e-5)


def test_a_release_without_a_calibration_has_no_unseen_bias(tmp_path):
    (tmp_path / "grid_prior.json").write_text(json.dumps({"config": {}}))
    assert release_unseen_bias(tmp_path) == 0.0
    (tmp_path / "grid_prior.json").write_text(json.dumps({"calibration": {"unseen_bias": 0.5}}))
    assert release_unseen_bias(tmp_path) == 0.5
    assert all(isinstance(release_unseen_bias(folder), float) for folder in GRID_RELEASES.values())
