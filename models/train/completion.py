r"""Train the completion network (Chamfer-L1 + a normal loss), resumable, logged, seeded.

    python -m models.completion.data --shards data/train --out data/completion/train.npz --chunk 40
    python -m models.completion.data --shards data/val --out data/completion/val.npz
    LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2 \\
    MALLOC_CONF=dirty_decay_ms:-1,muzzy_decay_ms:-1 \\
    nice -n 19 python -m models.train.completion --run runs/completion --steps 20000

Pairs come from the caches of ``models.completion.data`` (partial and complete both in the
PARTIAL's unit-sphere frame); the training glob is re-read every ``reload_every`` steps so that
chunks cut while training runs join in. Each step draws ``batch_size`` pairs, rotates partial and
target together by a random angle about z and mirrors x at random (scans of real parts come in
any heading), and draws ``target_points`` of the part's cached surface samples as the target.

Loss: ``coarse_weight * CD-L1(coarse, target) + CD-L1(fine, target) + normal_weight *
normal_loss(fine)``, with CD-L1 the mean of the two directed mean nearest-neighbour Euclidean
distances (PCN's CD-L1 / 2). The network predicts points only and the pipeline estimates the
completed cloud's normals by PCA over its neighbours, so the normal loss acts on exactly that
local geometry: each fine point is matched to its nearest target point, and the point and its
``normal_k`` nearest fine neighbours are pulled into the target's tangent plane (mean
``|(x_j - t) . n_t|``). Chamfer alone leaves the fine points in a shell around the surface
whose PCA normals tilt; this term flattens the shell along the true normal. Nearest
neighbours are found with one matrix product under ``no_grad`` and only the matched pairs carry
gradients, which is 10x cheaper on the CPU than differentiating ``torch.cdist``.

The run directory holds ``last.pt`` (model, optimiser, step, RNG states; atomic, every
``checkpoint_every_s`` and at the end), ``best.pt`` (weights with the lowest validation CD-L1
of the fine output), ``config.json`` and ``log.jsonl`` (``{"kind": "train", "step", "loss",
"cd_fine", "cd_coarse", "lr", "s_per_step", "wall_s"}``, ``{"kind": "val", "step", "cd_l1"}``).
The same command with the same ``--run`` resumes. ``--device cuda`` runs it on a GPU unchanged.
``--export-dir models/weights`` writes ``best.pt``'s weights as the shipped, hash-recorded
``completion.pt`` / ``completion.json``.
"""

from __future__ import annotations

import glob
import json
import math
import os
import random
import signal
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from jaxtyping import Float
from torch import Tensor

from models.completion.data import PairSet, load_cache
from models.nets.completion import CompletionConfig, CompletionNetwork, count_parameters, save_completion

#: the architecture trained and shipped
DEFAULT_NET = CompletionConfig()


@dataclass(frozen=True)
class TrainConfig:
    """One training run (written to ``config.json`` in the run directory)."""

    run: Path = Path("runs/completion")
    """run directory (checkpoints, log); an existing run is resumed"""
    train_glob: str = "data/completion/train_*.npz"
    """pair caches to train on (re-read every ``reload_every`` steps)"""
    val_cache: Path = Path("data/completion/val.npz")
    """held-out pair cache for validation"""
    steps: int = 20_000
    """total optimiser steps (a resumed run continues up to this count)"""
    batch_size: int = 8
    """pairs per step"""
    target_points: int = 2048
    """complete-surface points per target"""
    lr: float = 1e-3
    """Adam learning rate at the start"""
    lr_final: float = 1e-4
    """cosine decay from lr to lr_final over ``steps``"""
    coarse_weight: float = 0.5
    """weight of the coarse Chamfer term"""
    normal_weight: float = 1.0
    """weight of the normal (tangent-plane) loss on the fine output; 0 = Chamfer only"""
    normal_k: int = 8
    """fine neighbours per point in the normal loss (PCA normals use 16 at inference)"""
    init_from: Path | None = None
    """warm start: shipped weights (``completion.pt``) loaded into a NEW run (ignored when the
    run already has ``last.pt``); optimiser and step start fresh"""
    seed: int = 0
    """seeds python, numpy and torch"""
    device: str = "cpu"
    """torch device"""
    threads: int = 2
    """torch CPU threads"""
    val_every: int = 100
    """steps between validations"""
    val_pairs: int = 96
    """validation pairs (a fixed, evenly spaced subset of the val cache)"""
    checkpoint_every_s: float = 120.0
    """seconds between ``last.pt`` writes"""
    reload_every: int = 200
    """steps between re-reads of ``train_glob`` (new chunks)"""
    log_every: int = 10
    """steps between train log lines"""
    max_wall_s: float = 0.0
    """stop after this many seconds of this invocation (0: no limit)"""


def knn_indices(
    a: Float[Tensor, "B N 3"], b: Float[Tensor, "B M 3"], k: int, *, exclude_self: bool = False
) -> Tensor:
    """(B, N, k) int64: indices into ``b`` of the k nearest points to each point of ``a`` (no
    gradient). ``exclude_self`` (``b`` is ``a``): skip each point's own index, the first hit.

    On the CPU a kd-tree per cloud (pykdtree, ~1 ms for 2048 x 2048); on a GPU one matrix
    product, whose (B, N, M) temporaries are what makes it slow on a shared CPU.
    """
    skip = 1 if exclude_self else 0
    with torch.no_grad():
        if a.device.type == "cpu":
            from pykdtree.kdtree import KDTree

            an = a.detach().float().numpy()
            bn = b.detach().float().numpy()
            out = [
                KDTree(bn[i]).query(an[i], k=k + skip)[1].reshape(len(an[i]), k + skip)[:, skip:]
                for i in range(len(an))
            ]
            return torch.from_numpy(np.stack(out).astype(np.int64))
        d = (a * a).sum(-1)[:, :, None] + (b * b).sum(-1)[:, None, :] - 2.0 * a @ b.transpose(1, 2)
        return d.topk(k + skip, dim=2, largest=False).indices[:, :, skip:]


def nearest(a: Float[Tensor, "B N 3"], b: Float[Tensor, "B M 3"]) -> Tensor:
    """(B, N) int64: index into ``b`` of the nearest point to each point of ``a`` (no gradient)."""
    return knn_indices(a, b, 1)[..., 0]


def _gather(b: Tensor, idx: Tensor) -> Tensor:
    return torch.gather(b, 1, idx[..., None].expand(-1, -1, 3))


def self_neighbours(a: Float[Tensor, "B N 3"], k: int) -> Tensor:
    """(B, N, k) int64: the k nearest OTHER points of ``a`` to each of its points (no gradient)."""
    return knn_indices(a, a, k, exclude_self=True)


def normal_loss(
    points: Float[Tensor, "B N 3"],
    target: Float[Tensor, "B M 3"],
    target_normals: Float[Tensor, "B M 3"],
    k: int = 8,
) -> Tensor:
    """Mean tangent-plane residual ``|(x_j - t_i) . n_i|`` over each point i of ``points`` and its
    ``k`` nearest neighbours j (i itself included), with t_i, n_i the nearest target point and its
    unit normal; 0 when every neighbourhood lies in the plane of its matched surface point.
    """
    match = nearest(points, target)  # (B, N)
    t = _gather(target, match)  # (B, N, 3)
    n = _gather(target_normals, match)
    nb = self_neighbours(points, k)  # (B, N, k)
    b, npts, _ = nb.shape
    neigh = torch.gather(points, 1, nb.reshape(b, npts * k, 1).expand(-1, -1, 3)).reshape(b, npts, k, 3)
    local = torch.cat([points.unsqueeze(2), neigh], dim=2) - t.unsqueeze(2)  # (B, N, k+1, 3)
    return (local * n.unsqueeze(2)).sum(-1).abs().mean()


def chamfer_l1(a: Float[Tensor, "B N 3"], b: Float[Tensor, "B M 3"]) -> Tensor:
    """Mean over the batch of 0.5 * (mean_a min_b |a-b| + mean_b min_a |a-b|), differentiable."""
    da = (a - _gather(b, nearest(a, b))).square().sum(-1).add(1e-12).sqrt().mean(1)
    db = (b - _gather(a, nearest(b, a))).square().sum(-1).add(1e-12).sqrt().mean(1)
    return (0.5 * (da + db)).mean()


def _augment(
    rng: np.random.Generator, partial: np.ndarray, target: np.ndarray, normals: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = rng.uniform(0.0, 2.0 * math.pi)
    c, s = math.cos(t), math.sin(t)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)
    if rng.random() < 0.5:
        rot = rot @ np.diag([-1.0, 1.0, 1.0]).astype(np.float32)
    # an orthogonal map: normals transform like the points
    return partial @ rot.T, target @ rot.T, normals @ rot.T


def make_batch(
    pairs: PairSet, idx: np.ndarray, target_points: int, rng: np.random.Generator, augment: bool
) -> tuple[Tensor, Tensor, Tensor]:
    """Partial (B, N, 3), target (B, target_points, 3) and its unit normals (B, target_points, 3),
    all in the partial's unit frame.
    """
    ps, ts, ns = [], [], []
    for i in idx:
        tgt, nrm = pairs.target(int(i))
        pick = rng.choice(len(tgt), target_points, replace=False)
        tgt, nrm = tgt[pick], nrm[pick]
        p = pairs.partial[int(i)]
        if augment:
            p, tgt, nrm = _augment(rng, p, tgt, nrm)
        ps.append(p)
        ts.append(tgt)
        ns.append(nrm)

    def tensor(xs: list[np.ndarray]) -> Tensor:
        return torch.from_numpy(np.stack(xs).astype(np.float32))

    return tensor(ps), tensor(ts), tensor(ns)


def _load_train(pattern: str) -> tuple[PairSet | None, list[str]]:
    files = sorted(glob.glob(pattern))
    if not files:
        return None, []
    sets = [load_cache(Path(f)) for f in files]
    offset, parts = 0, []
    for s in sets:
        parts.append(s.part + offset)
        offset += len(s.complete)
    merged = PairSet(
        partial=np.concatenate([s.partial for s in sets]),
        part=np.concatenate(parts),
        center=np.concatenate([s.center for s in sets]),
        scale=np.concatenate([s.scale for s in sets]),
        preset=np.concatenate([s.preset for s in sets]),
        complete=np.concatenate([s.complete for s in sets]),
        complete_normals=np.concatenate([s.complete_normals for s in sets]),
        family=np.concatenate([s.family for s in sets]),
    )
    return merged, files


def evaluate(
    model: CompletionNetwork, pairs: PairSet, idx: np.ndarray, device: str, target_points: int
) -> dict:
    """Fine output over pairs ``idx`` (fixed targets: seed 0, no augmentation): mean CD-L1
    ``cd_l1`` and ``normal_consistency``, the mean ``|n_pca . n_true|`` between the PCA normals
    the pipeline would estimate on the fine output (16 neighbours) and the true normal of each
    point's nearest target point.
    """
    from models.preprocess.normals import pca_normals

    model.eval()
    rng = np.random.default_rng(0)
    cd_total, nc_total = 0.0, 0.0
    with torch.inference_mode():
        for s in range(0, len(idx), 16):
            p, t, n = make_batch(pairs, idx[s : s + 16], target_points, rng, augment=False)
            _, fine = model(p.to(device))
            fine, t = fine.float().cpu(), t.cpu()
            cd_total += float(chamfer_l1(fine, t)) * len(p)
            match = nearest(fine, t)
            for b in range(len(p)):
                est = pca_normals(fine[b].numpy().astype(np.float64), 16)
                true = n[b].numpy()[match[b].numpy()]
                nc_total += float(np.abs((est * true).sum(-1)).mean())
    model.train()
    return {"cd_l1": cd_total / len(idx), "normal_consistency": nc_total / len(idx)}


def _atomic_save(obj: dict, path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def train(cfg: TrainConfig, net: CompletionConfig = DEFAULT_NET) -> dict:
    """Run (or resume) training; returns the last log entry."""
    run = Path(cfg.run)
    run.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = CompletionNetwork(net).to(cfg.device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    step, best, wall_before = 0, float("inf"), 0.0
    last = run / "last.pt"
    if last.exists():
        ck = torch.load(last, map_location=cfg.device, weights_only=False)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        step, best, wall_before = ck["step"], ck["best"], ck["wall_s"]
        rng = np.random.default_rng()
        rng.bit_generator.state = ck["rng"]["numpy_gen"]
        torch.set_rng_state(ck["rng"]["torch"])
    elif cfg.init_from is not None:
        model.load_state_dict(torch.load(cfg.init_from, map_location=cfg.device, weights_only=True))
    (run / "config.json").write_text(
        json.dumps({"train": {k: str(v) for k, v in asdict(cfg).items()}, "net": net.to_dict()}, indent=2)
    )
    logf = (run / "log.jsonl").open("a")

    def write(entry: dict) -> None:
        logf.write(json.dumps(entry) + "\n")
        logf.flush()

    val = load_cache(cfg.val_cache)
    val_idx = np.linspace(0, len(val) - 1, min(cfg.val_pairs, len(val))).astype(np.int64)
    pairs, files = _load_train(cfg.train_glob)
    if pairs is None:
        raise FileNotFoundError(f"no training caches match {cfg.train_glob}")
    write(
        {
            "kind": "start",
            "step": step,
            "pairs": len(pairs),
            "files": len(files),
            "params": count_parameters(model),
        }
    )

    stop = {"requested": False}

    def on_signal(signum, frame):  # finish the step, save, exit
        stop["requested"] = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    t_start = t_ckpt = time.time()

    def save(path: Path) -> None:
        _atomic_save(
            {
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "step": step,
                "best": best,
                "wall_s": wall_before + time.time() - t_start,
                "rng": {"numpy_gen": rng.bit_generator.state, "torch": torch.get_rng_state()},
                "net": net.to_dict(),
            },
            path,
        )

    model.train()
    entry: dict = {}
    t_log = time.time()
    while step < cfg.steps:
        if step % cfg.reload_every == 0 and step > 0:
            new, new_files = _load_train(cfg.train_glob)
            if new is not None and len(new_files) > len(files):
                pairs, files = new, new_files
                write({"kind": "reload", "step": step, "pairs": len(pairs), "files": len(files)})
        lr = cfg.lr_final + 0.5 * (cfg.lr - cfg.lr_final) * (1 + math.cos(math.pi * step / cfg.steps))
        for g in opt.param_groups:
            g["lr"] = lr
        p, t, n = make_batch(
            pairs, rng.integers(len(pairs), size=cfg.batch_size), cfg.target_points, rng, True
        )
        p, t, n = p.to(cfg.device), t.to(cfg.device), n.to(cfg.device)
        coarse, fine = model(p)
        cd_c, cd_f = chamfer_l1(coarse, t), chamfer_l1(fine, t)
        loss = cfg.coarse_weight * cd_c + cd_f
        nl = normal_loss(fine, t, n, cfg.normal_k) if cfg.normal_weight else torch.zeros(())
        loss = loss + cfg.normal_weight * nl
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        if step % cfg.log_every == 0:
            now = time.time()
            entry = {
                "kind": "train",
                "step": step,
                "loss": float(loss.detach()),
                "cd_fine": float(cd_f.detach()),
                "cd_coarse": float(cd_c.detach()),
                "normal": float(nl.detach()),
                "lr": lr,
                "s_per_step": (now - t_log) / cfg.log_every,
                "wall_s": wall_before + now - t_start,
            }
            t_log = now
            write(entry)
        if step % cfg.val_every == 0 or step == cfg.steps:
            metrics = evaluate(model, val, val_idx, cfg.device, cfg.target_points)
            cd = metrics["cd_l1"]
            write({"kind": "val", "step": step, **metrics})
            if cd < best:
                best = cd
                _atomic_save(
                    {
                        "model": model.state_dict(),
                        "step": step,
                        "val_cd_l1": cd,
                        "val": metrics,
                        "net": net.to_dict(),
                    },
                    run / "best.pt",
                )
        if time.time() - t_ckpt > cfg.checkpoint_every_s:
            save(last)
            t_ckpt = time.time()
        if stop["requested"] or (cfg.max_wall_s and time.time() - t_start > cfg.max_wall_s):
            break
    save(last)
    for sig, handler in previous.items():
        signal.signal(sig, handler)
    write(
        {"kind": "stop", "step": step, "best_val_cd_l1": best, "wall_s": wall_before + time.time() - t_start}
    )
    logf.close()
    return entry


def _run_train_config(run: Path) -> dict:
    """The run's recorded TrainConfig (strings, as ``config.json`` holds them), or {}."""
    path = run / "config.json"
    return json.loads(path.read_text()).get("train", {}) if path.exists() else {}


def export(run: Path, checkpoint_dir: Path) -> dict:
    """Write ``run/best.pt``'s weights as ``completion.pt`` + ``completion.json`` in ``checkpoint_dir``."""
    ck = torch.load(Path(run) / "best.pt", map_location="cpu", weights_only=False)
    model = CompletionNetwork(CompletionConfig(**ck["net"]))
    model.load_state_dict(ck["model"])
    steps_done = 0
    log = Path(run) / "log.jsonl"
    wall = 0.0
    if log.exists():
        for line in log.read_text().splitlines():
            e = json.loads(line)
            steps_done = max(steps_done, int(e.get("step", 0)))
            wall = max(wall, float(e.get("wall_s", 0.0)))
    return save_completion(
        model,
        checkpoint_dir,
        provenance={
            "best_step": ck["step"],
            "val_cd_l1": ck["val_cd_l1"],
            "val_normal_consistency": ck.get("val", {}).get("normal_consistency"),
            "steps_trained": steps_done,
            "wall_s": wall,
            "trained_by": "models.train.completion",
            "train_config": _run_train_config(Path(run)),
            "parameters": count_parameters(model),
        },
    )


def _cli() -> None:
    import typer

    from models.options import option_fields
    from models.options_cli import config_values, with_option_flags

    def main(
        export_dir: str = typer.Option(
            "", help="export the run's best.pt as the shipped weights here, instead of training"
        ),
        **options: Any,
    ) -> None:
        """Train (or resume) the completion network; every option but --export-dir is a field of TrainConfig."""
        if export_dir:
            print(json.dumps(export(Path(options["run"]), Path(export_dir)), indent=2))
            return
        print(json.dumps(train(TrainConfig(**config_values(TrainConfig, options)))))

    typer.run(with_option_flags(main, {"Options": option_fields(TrainConfig)}))


if __name__ == "__main__":
    _cli()
