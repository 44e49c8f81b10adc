r"""Train the occupancy network (BCE on occupancy samples), resumable, logged, seeded.

    LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2 \\
    MALLOC_CONF=dirty_decay_ms:-1,muzzy_decay_ms:-1 \\
    python -m models.train.occupancy --config light --run runs/occ-light --steps 10000 \\
        --source shards --data-dir data/train --val-dir data/val

The run directory holds ``last.pt`` (model, optimiser, step, RNG states, written atomically
every ``checkpoint_every_s`` seconds and at the end), ``best.pt`` (the weights with the best
validation IoU so far), ``config.json`` and ``log.jsonl`` (one JSON object per line: training
entries ``{"kind": "train", "step", "loss", "s_per_step", "wall_s", ...}`` and validation
entries ``{"kind": "val", "step", "iou", "loss"}``). Starting again with the same ``--run``
resumes from ``last.pt``; SIGTERM or Ctrl-C stops cleanly after the current step (``last.pt``
written). The same script runs on a GPU (``--device cuda``).
"""

from __future__ import annotations

import json
import os
import random
import signal
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from models.nets.config import NetConfig, get_net_config
from models.nets.occupancy import OccupancyNetwork, count_parameters
from models.train.data import (
    Batch,
    OccupancyStream,
    SampleConfig,
    collate,
    make_sample,
    part_loaders,
)


@dataclass(frozen=True)
class TrainConfig:
    """One training run (frozen; written to ``config.json`` in the run directory)."""

    config: str = "light"
    """network preset (models.nets.config.NET_PRESETS)"""
    run: Path = Path("runs/occ-light")
    """run directory (checkpoints, log); an existing run is resumed"""
    steps: int = 10_000
    """total optimiser steps (a resumed run continues up to this count)"""
    batch_size: int = 4
    """parts per step"""
    input_points: int = 0
    """encoder input points; 0 = the preset's input_points"""
    queries: int = 1024
    """occupancy queries per part"""
    lr: float = 1e-3
    """Adam learning rate (the paper's 1e-4 is for 60k steps; a short CPU budget needs more)"""
    lr_final: float = 1e-4
    """cosine decay from lr to lr_final over ``steps``"""
    bf16: bool = True
    """bfloat16 autocast (CPU with AMX / GPU); batch norm and the loss stay float32"""
    seed: int = 0
    """seeds python, numpy and torch; the data stream is seeded by (seed, resume step)"""
    source: str = "generated"
    """part source: generated (train split: shards from data_dir when present, else made on the
    fly) | train-shards (train split, only the shards already in data_dir, which may grow while
    training runs) | shards (every file of data_dir) | primitives (models.train.data.PART_SOURCES)"""
    data_dir: Path | None = None
    """training shards"""
    train_seeds: tuple[int, int] = (0, 2000)
    """index range of training parts of the train split (sources generated / primitives)"""
    val_dir: Path | None = None
    """validation shards (the val split); parts missing there are made on the fly"""
    val_seeds: tuple[int, int] = (0, 6)
    """index range of held-out validation parts (the val split for generated; primitives
    offset these seeds by 900000 so they never meet training seeds)"""
    val_parts: int = 6
    """validation parts (fixed inputs, partial scans when available)"""
    val_queries: int = 20_000
    """uniform queries per validation part for IoU"""
    val_every: int = 250
    """steps between validations"""
    checkpoint_every_s: float = 300.0
    """seconds between ``last.pt`` writes"""
    log_every: int = 10
    """steps between training log lines"""
    workers: int = 1
    """data loader worker processes (kd-tree, FPS, labels); 0 = in the training process"""
    threads: int = 2
    """torch intra-op threads of the training process"""
    device: str = "cpu"
    """torch device"""
    partial_share: float = 0.7
    """probability that an input is a partial virtual scan (else complete surface samples)"""
    max_wall_s: float = 0.0
    """stop (with a checkpoint) after this many seconds of this invocation; 0 = no limit"""
    completion_share: float = 0.0
    """probability that a partial-scan input is replaced by the completion network's output
    (fine-tuning on stage 1's output; ``SampleConfig.completion_share``); validation is unchanged"""
    completion_cache: Path | None = None
    """folder of completed scans shared by loader workers and runs (``SampleConfig.completion_cache``);
    None: each worker keeps its parts' completions in memory only"""
    offset_scale: float = 0.0
    """decoder offset scale (``NetConfig.offset_scale``); 0 = the preset's"""
    ablate: str = ""
    """ablation flags set on the preset, comma-separated: no_dc, no_lsa, no_ba (paper Table 6).
    With ``init_from`` the removed modules' weights are dropped and the rest is warm-started"""
    init_from: Path | None = None
    """warm start: a state dict (e.g. ``models/weights/occupancy.pt``) loaded into a NEW run
    (ignored when the run already has ``last.pt``); the optimiser and step start fresh"""


# ------------------------------------------------------------------ helpers

#: the held-out counterpart of each training source
VAL_SOURCES: dict[str, str] = {
    "generated": "generated-val",
    "train-shards": "generated-val",
    "shards": "shards",
    "primitives": "primitives",
}


def _to(batch: Batch, device: str) -> Batch:
    return Batch(
        batch.points.to(device),
        batch.graph.to(device),
        batch.queries.to(device),
        batch.query_idx.to(device),
        batch.labels.to(device),
    )


def _atomic_save(obj: dict, path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _rng_state() -> dict:
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }


def _set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def _worker_init(_: int) -> None:
    # the loader worker shares the 2 cores with the training process: one thread, no oversubscription
    torch.set_num_threads(1)


def lr_at(cfg: TrainConfig, step: int) -> float:
    """The learning rate at ``step``: cosine decay from ``cfg.lr`` to ``cfg.lr_final`` over ``cfg.steps``."""
    t = min(1.0, step / max(1, cfg.steps))
    return cfg.lr_final + 0.5 * (cfg.lr - cfg.lr_final) * (1 + np.cos(np.pi * t))


def iou_from_logits(logits: torch.Tensor, labels: torch.Tensor) -> float:
    """IoU of the predicted inside (logit > 0) and the labelled inside; 1.0 when both are empty."""
    pred = logits > 0
    gt = labels > 0.5
    union = (pred | gt).sum().item()
    return float((pred & gt).sum().item() / union) if union else 1.0


def forward_loss(
    net: OccupancyNetwork, batch: Batch, bf16: bool, device: str
) -> tuple[torch.Tensor, torch.Tensor]:
    dev_type = "cuda" if device.startswith("cuda") else "cpu"
    with torch.autocast(dev_type, dtype=torch.bfloat16, enabled=bf16):
        logits = net(batch.points, batch.graph, batch.queries, batch.query_idx)
    logits = logits.float()
    return F.binary_cross_entropy_with_logits(logits, batch.labels), logits


def build_val_batches(cfg: TrainConfig, net_cfg: NetConfig, sample_cfg: SampleConfig) -> list[Batch]:
    """Fixed validation samples: partial inputs (when the source has scans), uniform queries."""
    seeds = range(*cfg.val_seeds)
    if cfg.source == "shards":
        loaders = part_loaders("shards", range(0), cfg.val_dir)
    elif cfg.source == "primitives":
        loaders = part_loaders("primitives", range(seeds.start + 900_000, seeds.stop + 900_000), None)
    else:
        loaders = part_loaders(VAL_SOURCES[cfg.source], seeds, cfg.val_dir)
    loaders = loaders[: cfg.val_parts]
    vcfg = replace(
        sample_cfg,
        queries=cfg.val_queries,
        near_share=0.0,
        partial_share=1.0,
        input_noise=0.0,
        completion_share=0.0,
    )
    rng = np.random.default_rng(12345)
    return [collate([make_sample(load(), net_cfg, vcfg, rng)]) for load in loaders]


@torch.inference_mode()
def validate(net: OccupancyNetwork, batches: list[Batch], cfg: TrainConfig) -> dict:
    """Mean IoU and BCE loss of ``net`` over the validation batches, with each batch's IoU; the
    network is back in training mode afterwards.
    """
    net.eval()
    ious, losses = [], []
    for b in batches:
        b = _to(b, cfg.device)
        loss, logits = forward_loss(net, b, cfg.bf16, cfg.device)
        ious.append(iou_from_logits(logits, b.labels))
        losses.append(float(loss))
    net.train()
    return {"iou": float(np.mean(ious)), "loss": float(np.mean(losses)), "ious": ious}


# ------------------------------------------------------------------ main loop


ABLATIONS: tuple[str, ...] = ("no_dc", "no_lsa", "no_ba")


def with_ablations(net_cfg: NetConfig, ablate: str) -> NetConfig:
    """``net_cfg`` with exactly the comma-separated ablation flags of ``ablate`` set (others off)."""
    flags = {f.strip() for f in ablate.split(",") if f.strip()}
    unknown = flags - set(ABLATIONS)
    if unknown:
        raise ValueError(f"unknown ablation(s) {sorted(unknown)}; choose from {list(ABLATIONS)}")
    # Any: the ** call is checked against every NetConfig field, the ablation flags are its bools
    switches: dict[str, Any] = {f: f in flags for f in ABLATIONS}
    return replace(net_cfg, **switches)


def warm_start_offset_scale(weights: Path) -> float:
    """The decoder offset scale that ``weights`` were trained with: from the export's sidecar
    ``<name>.json`` (``net_config.offset_scale``), else the run's ``config.json`` beside a
    checkpoint; 1.0 (the value before the option existed) when neither names it.
    """
    for meta, key in ((weights.with_suffix(".json"), "net_config"), (weights.parent / "config.json", "net")):
        if meta.exists():
            return float(json.loads(meta.read_text()).get(key, {}).get("offset_scale", 1.0))
    return 1.0


def rescale_offset_weights(state: dict, from_scale: float, to_scale: float) -> dict:
    """Weights that compute the same function when the decoder's offset scale changes from
    ``from_scale`` to ``to_scale``: the offset columns (the last 3 inputs) of the decoder's first
    layer are divided by the ratio. Adam's steps are about the same size whatever the scale, so
    after the change the offset weights effectively learn ``to_scale / from_scale`` times faster.
    """
    key = "decoder.relative.net.0.weight"
    if from_scale == to_scale or key not in state:
        return state
    state = dict(state)
    w = state[key].clone()
    w[:, -3:] *= from_scale / to_scale
    state[key] = w
    return state


def train(cfg: TrainConfig) -> dict:
    """Run (or resume) training; returns the last log entry."""
    torch.set_num_threads(cfg.threads)
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    run = Path(cfg.run)
    run.mkdir(parents=True, exist_ok=True)
    net_cfg = get_net_config(cfg.config)
    if cfg.input_points:
        net_cfg = replace(net_cfg, input_points=cfg.input_points)
    if cfg.offset_scale:
        net_cfg = replace(net_cfg, offset_scale=cfg.offset_scale)
    net_cfg = with_ablations(net_cfg, cfg.ablate)
    sample_cfg = SampleConfig(
        input_points=net_cfg.input_points,
        queries=cfg.queries,
        partial_share=cfg.partial_share,
        completion_share=cfg.completion_share,
        completion_cache=Path(cfg.completion_cache) if cfg.completion_cache else None,
    )
    net = OccupancyNetwork(net_cfg).to(cfg.device)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    step, best_iou, wall_before = 0, -1.0, 0.0
    last = run / "last.pt"
    if last.exists():
        ck = torch.load(last, map_location=cfg.device, weights_only=False)
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        step, best_iou, wall_before = ck["step"], ck["best_iou"], ck["wall_s"]
        _set_rng_state(ck["rng"])
    elif cfg.init_from is not None:
        state = torch.load(cfg.init_from, map_location=cfg.device, weights_only=True)
        state = rescale_offset_weights(state, warm_start_offset_scale(cfg.init_from), net_cfg.offset_scale)
        # the modules an ablation removes are the only weights that may be left over
        removed = set(OccupancyNetwork(with_ablations(net_cfg, "")).state_dict()) - set(net.state_dict())
        state = {k: v for k, v in state.items() if k not in removed}
        missing, unexpected = net.load_state_dict(state, strict=False)
        # only modules that are new since those weights (zero-initialised) may be missing
        if unexpected or any(not k.startswith("encoder.global_") for k in missing):
            raise ValueError(
                f"{cfg.init_from} does not fit {cfg.config}: missing {missing}, unexpected {unexpected}"
            )
    (run / "config.json").write_text(
        json.dumps(
            {"train": asdict(cfg), "net": net_cfg.to_dict(), "parameters": count_parameters(net)},
            default=str,
            indent=2,
        )
    )
    log = (run / "log.jsonl").open("a")

    def write(entry: dict) -> None:
        log.write(json.dumps(entry) + "\n")
        log.flush()

    if cfg.source == "shards":
        loaders = part_loaders("shards", range(0), cfg.data_dir)
    else:
        loaders = part_loaders(cfg.source, range(*cfg.train_seeds), cfg.data_dir)
    t_val = time.time()
    val_batches = build_val_batches(cfg, net_cfg, sample_cfg)
    stream = OccupancyStream(loaders, net_cfg, sample_cfg, cfg.seed, epoch_seed=step)
    loader = torch.utils.data.DataLoader(
        stream,
        batch_size=cfg.batch_size,
        collate_fn=collate,
        num_workers=cfg.workers,
        worker_init_fn=_worker_init if cfg.workers else None,
        prefetch_factor=4 if cfg.workers else None,
        persistent_workers=bool(cfg.workers),
    )
    t_start = time.time()
    t_ckpt = t_start
    write(
        {
            "kind": "start",
            "step": step,
            "time": time.time(),
            "parts": len(loaders),
            "val_parts": len(val_batches),
            "val_build_s": time.time() - t_val,
            # each resumed phase may change lr, steps or inputs: the log keeps every phase's settings
            "config": json.loads(json.dumps(asdict(cfg), default=str)),
        }
    )

    def save(path: Path) -> None:
        _atomic_save(
            {
                "model": net.state_dict(),
                "optimizer": opt.state_dict(),
                "step": step,
                "best_iou": best_iou,
                "wall_s": wall_before + time.time() - t_start,
                "rng": _rng_state(),
                "net_config": net_cfg.to_dict(),
            },
            path,
        )

    # SIGTERM / SIGINT: finish the current step, write last.pt, stop (a clean, resumable stop)
    stop = {"requested": False}

    def request_stop(signum, frame) -> None:
        stop["requested"] = True

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    net.train()
    entry: dict = {}
    losses: list[float] = []
    t_log = time.time()
    wait = 0.0
    it = iter(loader)
    while step < cfg.steps:
        t0 = time.time()
        batch = _to(next(it), cfg.device)
        wait += time.time() - t0
        for g in opt.param_groups:
            g["lr"] = lr_at(cfg, step)
        loss, _ = forward_loss(net, batch, cfg.bf16, cfg.device)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        losses.append(float(loss.detach()))
        if step % cfg.log_every == 0:
            now = time.time()
            entry = {
                "kind": "train",
                "step": step,
                "loss": float(np.mean(losses)),
                "lr": lr_at(cfg, step),
                "s_per_step": (now - t_log) / len(losses),
                "data_wait_s": wait / len(losses),
                "wall_s": wall_before + now - t_start,
            }
            write(entry)
            losses, wait, t_log = [], 0.0, now
        if step % cfg.val_every == 0 or step == cfg.steps:
            v = validate(net, val_batches, cfg)
            write({"kind": "val", "step": step, "wall_s": wall_before + time.time() - t_start, **v})
            if v["iou"] > best_iou:
                best_iou = v["iou"]
                _atomic_save(
                    {
                        "model": net.state_dict(),
                        "net_config": net_cfg.to_dict(),
                        "step": step,
                        "val_iou": best_iou,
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
    write({"kind": "stop", "step": step, "best_iou": best_iou, "wall_s": wall_before + time.time() - t_start})
    log.close()
    return entry


def _cli() -> None:
    import typer

    from models.options_cli import config_command

    def run(config: TrainConfig) -> None:
        print(json.dumps(train(config), default=str))

    typer.run(
        config_command(
            TrainConfig, run, "Train the C2R3D occupancy network; every option is a field of TrainConfig."
        )
    )


if __name__ == "__main__":
    _cli()

__all__ = [
    "TrainConfig",
    "iou_from_logits",
    "lr_at",
    "rescale_offset_weights",
    "train",
    "validate",
    "warm_start_offset_scale",
    "with_ablations",
]
