r"""Where an occupancy network fails, and how big its decoder inputs are (docs/training.md).

    python -m bench.occupancy_probe --weights runs/init/session2-occupancy.pt \\
        --record runs/init/session2-occupancy.json --val-dir data/val

For the first ``--parts`` val shards, 4096 queries each (half near the surface, half uniform),
with complete-surface inputs and then with partial scans: accuracy and BCE on near-surface and
uniform queries at ``--level``, and the IoU on the uniform ones. Then, on one batch of test-style
samples, the spread of the decoder's offsets ``q - p`` (near / uniform queries) and of the
encoded features, and the mean absolute first-layer weight on feature and offset columns.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
import typer


def main(
    weights: Path = Path("models/weights/occupancy.pt"),
    record: Path = Path("models/weights/occupancy.json"),
    val_dir: Path = Path("data/val"),
    parts: int = 10,
    level: float = 0.4,
) -> None:
    from models.data.dataset import load_part
    from models.nets.config import NetConfig
    from models.nets.layers import gather_points
    from models.nets.occupancy import OccupancyNetwork
    from models.train.data import SampleConfig, collate, make_sample, part_from_shard

    torch.set_num_threads(1)
    net_cfg = NetConfig.from_dict(json.loads(record.read_text())["net_config"])
    net = OccupancyNetwork(net_cfg)
    state = torch.load(weights, weights_only=False)
    net.load_state_dict(state.get("model", state))
    net.eval()
    files = sorted(val_dir.glob("*.npz"))[:parts]
    loaded = [part_from_shard(load_part(f), f.stem) for f in files]
    n_near = 2048
    for name, share in (("complete", 0.0), ("partial", 1.0)):
        cfg = SampleConfig(input_points=net_cfg.input_points, queries=4096, partial_share=share)
        rng = np.random.default_rng(0)
        res: dict[str, list[float]] = {
            k: [] for k in ("near_acc", "near_bce", "uni_acc", "uni_bce", "uni_iou")
        }
        for part in loaded:
            b = collate([make_sample(part, net_cfg, cfg, rng)])
            with torch.no_grad():
                logits = net(b.points, b.graph, b.queries, b.query_idx)[0]
            y = b.labels[0] > 0.5
            pred = torch.sigmoid(logits) > level
            bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, y.float(), reduction="none")
            for key, sl in (("near", slice(0, n_near)), ("uni", slice(n_near, None))):
                res[f"{key}_acc"].append(float((pred[sl] == y[sl]).float().mean()))
                res[f"{key}_bce"].append(float(bce[sl].mean()))
            pu, yu = pred[n_near:], y[n_near:]
            res["uni_iou"].append(float((pu & yu).sum() / max(int((pu | yu).sum()), 1)))
        print(name, {k: round(float(np.mean(v)), 3) for k, v in res.items()})
    rng = np.random.default_rng(0)
    cfg = SampleConfig(input_points=net_cfg.input_points, queries=1024)
    b = collate([make_sample(p, net_cfg, cfg, rng) for p in loaded[:8]])
    with torch.no_grad():
        enc = net.encoder(b.points, b.graph)
        off = b.queries.unsqueeze(2) - gather_points(enc.points, b.query_idx)
    w = net.decoder.relative.net[0].weight
    print(
        "offsets near std",
        round(float(off[:, :512].std()), 3),
        "median length",
        round(float(off[:, :512].norm(dim=-1).median()), 3),
        "| uniform std",
        round(float(off[:, 512:].std()), 3),
        "median length",
        round(float(off[:, 512:].norm(dim=-1).median()), 3),
        "| features std",
        round(float(enc.features.std()), 3),
        "| first-layer |w| features",
        round(float(w[:, :-3].abs().mean()), 4),
        "offsets",
        round(float(w[:, -3:].abs().mean()), 4),
    )


if __name__ == "__main__":
    typer.run(main)
