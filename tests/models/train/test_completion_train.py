"""Completion training: the Chamfer and normal losses, a short seeded run, resume, export."""

from __future__ import annotations

import json

import numpy as np
import torch

from models.nets.completion import CompletionConfig, load_completion
from models.train.completion import (
    TrainConfig,
    _augment,
    chamfer_l1,
    export,
    nearest,
    normal_loss,
    self_neighbours,
    train,
)

SMALL = CompletionConfig(
    input_points=64, c1=8, c2=16, c3=16, latent=16, hidden=16, n_coarse=16, fold=4, fold_width=8
)


def test_nearest_matches_brute_force():
    g = torch.Generator().manual_seed(0)
    a, b = torch.rand(2, 50, 3, generator=g), torch.rand(2, 70, 3, generator=g)
    assert torch.equal(nearest(a, b), torch.cdist(a, b).argmin(dim=2))


def test_knn_indices_match_brute_force_for_several_neighbours():
    from models.train.completion import knn_indices

    g = torch.Generator().manual_seed(4)
    a, b = torch.rand(2, 30, 3, generator=g), torch.rand(2, 45, 3, generator=g)
    expected = torch.cdist(a, b).topk(3, dim=2, largest=False).indices
    got = knn_indices(a, b, 3)
    assert got.shape == (2, 30, 3) and got.dtype == torch.int64
    assert torch.equal(got.sort(dim=2).values, expected.sort(dim=2).values)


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


def _plane(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    xy = torch.rand(1, n, 2, generator=g)
    return torch.cat([xy, torch.zeros(1, n, 1)], dim=2)


def test_self_neighbours_excludes_the_point_and_matches_brute_force():
    a = torch.rand(2, 60, 3, generator=torch.Generator().manual_seed(3))
    d = torch.cdist(a, a)
    expected = d.topk(5, dim=2, largest=False).indices[:, :, 1:]
    got = self_neighbours(a, 4)
    assert torch.equal(got.sort(dim=2).values, expected.sort(dim=2).values)


def test_normal_loss_is_zero_in_the_tangent_plane_and_grows_off_it():
    target = _plane(400, 0)
    normals = torch.tensor([0.0, 0.0, 1.0]).expand(1, 400, 3).contiguous()
    in_plane = _plane(100, 1)
    assert float(normal_loss(in_plane, target, normals, k=6)) < 1e-6
    # a shell of +-0.02 around the plane: the residual is about its mean thickness
    g = torch.Generator().manual_seed(2)
    shell = in_plane + torch.tensor([0.0, 0.0, 1.0]) * (torch.rand(1, 100, 1, generator=g) * 0.04 - 0.02)
    assert 0.005 < float(normal_loss(shell, target, normals, k=6)) < 0.03
    # sliding within the plane costs nothing: the loss only sees the normal direction
    slid = in_plane + torch.tensor([0.3, -0.2, 0.0])
    assert float(normal_loss(slid, target, normals, k=6)) < 1e-6


def test_normal_loss_has_gradients_along_the_normal_only():
    target = _plane(200, 0)
    normals = torch.tensor([0.0, 0.0, 1.0]).expand(1, 200, 3).contiguous()
    pts = (_plane(50, 1) + torch.tensor([0.0, 0.0, 0.05])).requires_grad_(True)
    normal_loss(pts, target, normals, k=4).backward()
    assert float(pts.grad[..., 2].abs().sum()) > 0
    assert float(pts.grad[..., :2].abs().sum()) < 1e-6


def test_augment_turns_normals_with_the_points():
    rng = np.random.default_rng(0)
    target = _plane(50, 0)[0].numpy()
    normals = np.tile(np.array([[0.0, 0.0, 1.0]], np.float32), (50, 1))
    tilted = target @ np.array([[1, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]], np.float32).T
    tilted_n = normals @ np.array([[1, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]], np.float32).T
    _, t, n = _augment(rng, tilted[:10], tilted, tilted_n)
    # the points still lie in the plane through the origin whose normal is the turned normal
    assert np.abs((t * n).sum(-1)).max() < 1e-5
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)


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
    log = _log(cfg.run)
    kinds = [e["kind"] for e in log]
    assert kinds.count("train") == 4 and kinds.count("val") == 2 and kinds[-1] == "stop"
    val = [e for e in log if e["kind"] == "val"][-1]
    assert val["cd_l1"] > 0 and 0.0 <= val["normal_consistency"] <= 1.0
    assert all(e["normal"] > 0 for e in log if e["kind"] == "train")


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


def test_train_completion_warm_starts_from_shipped_weights(tmp_path):
    from dataclasses import replace

    from models.nets.completion import CompletionNetwork, save_completion

    start = CompletionNetwork(SMALL)
    save_completion(start, tmp_path / "w")
    cfg = replace(_config(tmp_path, steps=1), init_from=tmp_path / "w" / "completion.pt")
    train(cfg, SMALL)
    trained = torch.load(cfg.run / "last.pt", weights_only=False)["model"]
    # one step from the warm start stays close to it; a fresh init would not be
    diffs = [
        float((trained[k] - v).abs().max()) for k, v in start.state_dict().items() if v.is_floating_point()
    ]
    assert max(diffs) < 0.05


def test_export_writes_loadable_hashed_weights(tmp_path):
    cfg = _config(tmp_path)
    train(cfg, SMALL)
    record = export(cfg.run, tmp_path / "weights")
    assert record["steps_trained"] == 4 and "val_cd_l1" in record
    net, rec = load_completion(tmp_path / "weights")
    assert rec["sha256"] == record["sha256"] and net.config == SMALL
