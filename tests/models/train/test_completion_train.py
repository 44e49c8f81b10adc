"""Completion training: the Chamfer loss, a short seeded run, resume, export."""

from __future__ import annotations

import json

import numpy as np
import torch

from models.nets.completion import CompletionConfig, load_completion
from models.train.completion import TrainConfig, chamfer_l1, export, nearest, train

SMALL = CompletionConfig(
    input_points=64, c1=8, c2=16, c3=16, latent=16, hidden=16, n_coarse=16, fold=4, fold_width=8
)


def test_nearest_matches_brute_force():
    g = torch.Generator().manual_seed(0)
    a, b = torch.rand(2, 50, 3, generator=g), torch.rand(2, 70, 3, generator=g)
    assert torch.equal(nearest(a, b), torch.cdist(a, b).argmin(dim=2))


def test_chamfer_l1_zero_for_identical_sets_and_matches_brute_force():
    g = torch.Generator().manual_seed(1)
    a, b = torch.rand(1, 40, 3, generator=g), torch.rand(1, 60, 3, generator=g)
    assert float(chamfer_l1(a, a[:, torch.randperm(40)])) < 1e-5
    d = torch.cdist(a, b)[0]
    expected = 0.5 * (d.min(1).values.mean() + d.min(0).values.mean())
    assert abs(float(chamfer_l1(a, b)) - float(expected)) < 1e-5


def test_chamfer_l1_has_gradients():
    a = torch.rand(1, 30, 3, requires_grad=True)
    chamfer_l1(a, torch.rand(1, 20, 3)).backward()
    assert a.grad is not None and float(a.grad.abs().sum()) > 0


def _cache(path, n_parts=3, seed=0):
    rng = np.random.default_rng(seed)
    comp = rng.normal(size=(n_parts, 256, 3)).astype(np.float32)
    comp /= np.linalg.norm(comp, axis=2, keepdims=True)
    partial = np.stack([c[c[:, 2] > 0][:64] if (c[:, 2] > 0).sum() >= 64 else c[:64] for c in comp])
    np.savez(
        path,
        partial=np.repeat(partial, 2, axis=0),
        part=np.repeat(np.arange(n_parts), 2),
        center=np.zeros((2 * n_parts, 3)),
        scale=np.ones(2 * n_parts),
        preset=np.array(["single-view"] * 2 * n_parts),
        complete=comp,
        complete_normals=comp,
        family=np.array(["sphere"] * n_parts),
    )


def _config(tmp_path, run="run", steps=4):
    _cache(tmp_path / "train_000.npz")
    _cache(tmp_path / "val.npz", seed=1)
    return TrainConfig(
        run=tmp_path / run,
        train_glob=str(tmp_path / "train_*.npz"),
        val_cache=tmp_path / "val.npz",
        steps=steps,
        batch_size=2,
        target_points=128,
        val_every=2,
        val_pairs=4,
        log_every=1,
        threads=1,
    )


def _log(run):
    return [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]


def test_train_completion_writes_checkpoints_and_log(tmp_path):
    cfg = _config(tmp_path)
    train(cfg, SMALL)
    assert (cfg.run / "last.pt").exists() and (cfg.run / "best.pt").exists()
    kinds = [e["kind"] for e in _log(cfg.run)]
    assert kinds.count("train") == 4 and kinds.count("val") == 2 and kinds[-1] == "stop"


def test_train_completion_is_seeded(tmp_path):
    a = _config(tmp_path, "a")
    b = _config(tmp_path, "b")
    train(a, SMALL)
    train(b, SMALL)
    la = [e["loss"] for e in _log(a.run) if e["kind"] == "train"]
    lb = [e["loss"] for e in _log(b.run) if e["kind"] == "train"]
    assert la == lb


def test_train_completion_resumes(tmp_path):
    from dataclasses import replace

    cfg = _config(tmp_path, steps=2)
    train(cfg, SMALL)
    train(replace(cfg, steps=4), SMALL)
    steps = [e["step"] for e in _log(cfg.run) if e["kind"] == "train"]
    assert steps == [1, 2, 3, 4]
    assert torch.load(cfg.run / "last.pt", weights_only=False)["step"] == 4


def test_export_writes_loadable_hashed_weights(tmp_path):
    cfg = _config(tmp_path)
    train(cfg, SMALL)
    record = export(cfg.run, tmp_path / "weights")
    assert record["steps_trained"] == 4 and "val_cd_l1" in record
    net, rec = load_completion(tmp_path / "weights")
    assert rec["sha256"] == record["sha256"] and net.config == SMALL
