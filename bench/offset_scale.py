"""Does the decoder's offset scale speed up learning from scratch? (``NetConfig.offset_scale``)

    python -m bench.offset_scale --out bench/results/offset_scale.json

The overfit setting of ``tests/models/train/test_overfit.py`` (one primitive part, the tiny
preset a little wider, 512 complete-surface input points, 16 fixed batches of 4096 queries,
Adam 3e-3, no augmentation), trained from the same initialisation seed with the offsets ``q - p``
scaled by 1 (the paper's plain offsets) and by 10 (the presets), IoU on 8000 uniform queries
every 50 steps. The offsets of near-surface queries are ~0.1 in the unit sphere while the
latent features are O(1); the question is how many steps the first decoder layer needs before
it uses them. Single-threaded, so two processes can run side by side.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
import typer

from bench.env import RESULTS, stamp, write_json


def overfit_curve(scale: float, seed: int, steps: int = 300, every: int = 50) -> list[float]:
    """IoU every ``every`` steps of overfitting primitive part ``11 + seed`` with ``offset_scale``."""
    from models.nets.config import get_net_config
    from models.nets.occupancy import OccupancyNetwork
    from models.train.data import OVERFIT_SAMPLES, collate, make_sample, primitive_part, with_query_pool
    from models.train.occupancy import iou_from_logits

    torch.manual_seed(seed)
    cfg = replace(get_net_config("overfit"), offset_scale=scale)
    part = with_query_pool(primitive_part(11 + seed, n_surface=8000), seed=0)
    train_cfg = OVERFIT_SAMPLES
    held = collate(
        [make_sample(part, cfg, replace(train_cfg, queries=8000, near_share=0.0), np.random.default_rng(99))]
    )
    net = OccupancyNetwork(cfg)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    rng = np.random.default_rng(0)
    batches = [collate([make_sample(part, cfg, train_cfg, rng)]) for _ in range(16)]
    curve = []
    for step in range(1, steps + 1):
        b = batches[step % len(batches)]
        net.train()
        logits = net(b.points, b.graph, b.queries, b.query_idx)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, b.labels)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % every == 0:
            net.eval()
            with torch.no_grad():
                curve.append(
                    iou_from_logits(net(held.points, held.graph, held.queries, held.query_idx), held.labels)
                )
    return curve


def main(
    out: Path = RESULTS / "offset_scale.json",
    seeds: int = 2,
    steps: int = 300,
    scales: str = "1,10",
) -> None:
    """Overfit curves for each scale and seed; writes the JSON and prints one line per curve."""
    torch.set_num_threads(1)
    rows = []
    for seed in range(seeds):
        for scale in (float(s) for s in scales.split(",")):
            curve = overfit_curve(scale, seed, steps)
            rows.append(
                {"offset_scale": scale, "seed": seed, "iou_every_50_steps": [round(x, 3) for x in curve]}
            )
            print(rows[-1], flush=True)
    write_json(out, {"bench": "offset_scale", **stamp(), "steps": steps, "rows": rows})


if __name__ == "__main__":
    typer.run(main)
