r"""Seconds per training step of the occupancy network presets (fp32 vs bf16 autocast) and of the
grid prior's candidate sizes (``--net grid-prior``).

    LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2 MALLOC_CONF=dirty_decay_ms:-1,muzzy_decay_ms:-1 \\
    python -m bench.train_sweep --out runs/sweep.json

Runs a few optimiser steps per (preset, batch, points, queries, dtype) on fixed random batches
(neighbourhoods built once, outside the timing, as the loader worker does) and reports the
median step time. The machine is shared, so medians of a few steps are noisy: compare rows of
one run only. Prints one JSON line per setting and writes them all to ``--out``.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from models.nets.config import get_net_config
from models.nets.graph import build_encoder_graph, collate_graphs, query_neighbours
from models.nets.occupancy import OccupancyNetwork, count_parameters
from models.versions import cpu_model

SETTINGS = [
    # (preset, batch, points, queries)
    ("light", 4, 2048, 1024),
    ("light", 8, 2048, 1024),
    ("paper", 4, 2048, 1024),
    ("paper", 8, 3000, 2048),
]


def make_batch(cfg, b: int, n: int, q: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    pts, graphs, qs, qn, labels = [], [], [], [], []
    for _ in range(b):
        p = rng.normal(size=(n, 3)).astype(np.float32)
        p /= np.linalg.norm(p, axis=1, keepdims=True)
        g, enc = build_encoder_graph(p, cfg)
        qq = rng.uniform(-1, 1, (q, 3)).astype(np.float32)
        pts.append(p)
        graphs.append(g)
        qs.append(qq)
        qn.append(query_neighbours(enc, qq, cfg.decoder_k))
        labels.append((np.linalg.norm(qq, axis=1) < 1).astype(np.float32))
    t = torch.from_numpy
    return t(np.stack(pts)), collate_graphs(graphs), t(np.stack(qs)), t(np.stack(qn)), t(np.stack(labels))


def time_steps(preset: str, b: int, n: int, q: int, bf16: bool, steps: int) -> dict:
    cfg = replace(get_net_config(preset), input_points=n)
    torch.manual_seed(0)
    net = OccupancyNetwork(cfg)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    pts, graph, queries, qidx, labels = make_batch(cfg, b, n, q)
    times, losses = [], []
    for _ in range(steps + 1):  # the first step warms the allocator up and is dropped
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            logits = net(pts, graph, queries, qidx)
        loss = F.binary_cross_entropy_with_logits(logits.float(), labels)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
        losses.append(float(loss.detach()))
    return {
        "preset": preset,
        "batch": b,
        "points": n,
        "queries": q,
        "bf16": bf16,
        "parameters": count_parameters(net),
        "median_s_per_step": float(np.median(times[1:])),
        "min_s_per_step": float(np.min(times[1:])),
        "loss_first": losses[0],
        "loss_last": losses[-1],
    }


#: (grid prior preset, batch, queries per example)
GRID_SETTINGS = [("small", 4, 4096), ("small", 8, 2048), ("fine", 4, 4096), ("wide", 4, 4096)]


def time_grid_steps(preset: str, b: int, q: int, steps: int) -> dict:
    from models.nets.grid_prior import GRID_CHANNELS, QUERY_TERMS, GridPriorNet, get_grid_config
    from models.nets.grid_prior import count_parameters as grid_parameters

    cfg = get_grid_config(preset)
    torch.manual_seed(0)
    net = GridPriorNet(cfg)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    r = cfg.resolution
    grid = torch.rand(b, len(GRID_CHANNELS), r, r, r)
    queries = torch.rand(b, q, 3) * 2 - 1
    terms = torch.randn(b, q, len(QUERY_TERMS))
    labels = (queries.norm(dim=-1) < 0.7).float()
    times, losses = [], []
    for _ in range(steps + 1):
        t0 = time.perf_counter()
        loss = F.binary_cross_entropy_with_logits(net(grid, queries, terms), labels)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
        losses.append(float(loss.detach()))
    import resource

    return {
        "net": "grid-prior",
        "preset": preset,
        "resolution": r,
        "batch": b,
        "queries": q,
        "parameters": grid_parameters(net),
        "median_s_per_step": float(np.median(times[1:])),
        "min_s_per_step": float(np.min(times[1:])),
        "max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "loss_first": losses[0],
        "loss_last": losses[-1],
    }


def main(out: Path = Path("runs/sweep.json"), steps: int = 4, threads: int = 2, net: str = "c2r3d") -> None:
    torch.set_num_threads(threads)
    rows = []
    if net == "grid-prior":
        for preset, b, q in GRID_SETTINGS:
            r = time_grid_steps(preset, b, q, steps)
            r["cpu"] = cpu_model()
            r["threads"] = threads
            print(json.dumps(r), flush=True)
            rows.append(r)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(rows, indent=2))
        return
    for preset, b, n, q in SETTINGS:
        for bf16 in (False, True):
            r = time_steps(preset, b, n, q, bf16, steps)
            r["cpu"] = cpu_model()
            r["threads"] = threads
            print(json.dumps(r), flush=True)
            rows.append(r)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    import typer

    typer.run(main)
