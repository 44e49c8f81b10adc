"""Completion network: shapes, determinism, permutation invariance, hash-checked weights."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from models.errors import WeightsUnavailable
from models.nets.completion import (
    COMPLETION_FILE,
    COMPLETION_RECORD,
    CompletionConfig,
    CompletionNetwork,
    load_completion,
    save_completion,
)

SMALL = CompletionConfig(
    input_points=128, c1=16, c2=32, c3=32, latent=32, hidden=32, n_coarse=16, fold=4, fold_width=16
)


def _cloud(n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    p = torch.randn(2, n, 3, generator=g)
    return p / p.norm(dim=2, keepdim=True)


def test_completion_network_shapes():
    torch.manual_seed(0)
    coarse, fine = CompletionNetwork(SMALL)(_cloud(128))
    assert coarse.shape == (2, 16, 3)
    assert fine.shape == (2, SMALL.n_fine, 3) == (2, 64, 3)


def test_completion_network_default_output_is_2048_points():
    assert CompletionConfig().n_fine == 2048


def test_completion_network_eval_is_deterministic():
    torch.manual_seed(0)
    net = CompletionNetwork(SMALL).eval()
    x = _cloud(128)
    with torch.inference_mode():
        a, b = net(x)[1], net(x)[1]
    assert torch.equal(a, b)


def test_completion_latent_ignores_point_order():
    torch.manual_seed(0)
    net = CompletionNetwork(SMALL).eval()
    x = _cloud(128)
    perm = torch.randperm(128)
    with torch.inference_mode():
        assert torch.allclose(net.encode(x)[1], net.encode(x[:, perm])[1], atol=1e-5)


def test_untrained_completion_starts_from_the_partial_seeds():
    torch.manual_seed(0)
    net = CompletionNetwork(SMALL).eval()
    x = _cloud(128)
    with torch.inference_mode():
        coarse, fine = net(x)
    assert (coarse - x[:, :16]).abs().max() < 0.01
    assert (fine - coarse.repeat_interleave(4, dim=1)).abs().max() < SMALL.grid_scale + 0.01


def test_completion_network_rejects_too_few_points():
    with pytest.raises(ValueError):
        CompletionNetwork(SMALL)(torch.zeros(1, 8, 3))


def test_completion_network_rejects_channels_first():
    with pytest.raises(ValueError):
        CompletionNetwork(SMALL)(torch.zeros(2, 3, 128))


def test_completion_network_rejects_non_square_fold():
    with pytest.raises(ValueError):
        CompletionNetwork(CompletionConfig(fold=3))


def test_save_load_completion_round_trip(tmp_path):
    torch.manual_seed(1)
    net = CompletionNetwork(SMALL).eval()
    record = save_completion(net, tmp_path, provenance={"val_cd_l1": 0.1})
    assert record["config"]["n_coarse"] == 16 and len(record["sha256"]) == 64
    loaded, rec = load_completion(tmp_path)
    x = _cloud(128)
    with torch.inference_mode():
        assert torch.equal(net(x)[1], loaded(x)[1])
    assert rec["val_cd_l1"] == 0.1 and not loaded.training


def test_load_completion_missing_weights_raises(tmp_path):
    with pytest.raises(WeightsUnavailable):
        load_completion(tmp_path)


def test_load_completion_corrupt_weights_raises(tmp_path):
    save_completion(CompletionNetwork(SMALL), tmp_path)
    path = tmp_path / COMPLETION_FILE
    data = bytearray(path.read_bytes())
    data[-10] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(WeightsUnavailable, match="SHA-256"):
        load_completion(tmp_path)


def test_load_completion_wrong_architecture_raises(tmp_path):
    save_completion(CompletionNetwork(SMALL), tmp_path)
    record = json.loads((tmp_path / COMPLETION_RECORD).read_text())
    record["config"]["latent"] = 64
    (tmp_path / COMPLETION_RECORD).write_text(json.dumps(record))
    with pytest.raises(WeightsUnavailable, match="do not fit"):
        load_completion(tmp_path)


def test_completion_network_output_stays_finite_for_tiny_clouds():
    net = CompletionNetwork(SMALL).eval()
    with torch.inference_mode():
        fine = net(torch.zeros(1, 128, 3))[1]
    assert np.isfinite(fine.numpy()).all()
