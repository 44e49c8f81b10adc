"""Export a training run's best weights as a shippable checkpoint directory.

    python -m models.train.export --run runs/occ-light --out models/weights

Reads ``--which`` (``last.pt`` by default; ``best.pt`` holds the weights with the best
validation IoU at level 0.5) and writes ``occupancy.pt`` + ``occupancy.json`` (SHA-256, config,
steps, wall time, machine) through ``models.checkpoints.save_weights``.

Iso-level calibration: a briefly trained network is under-confident (inside probabilities
around 0.4), so marching cubes at 0.5 finds no surface. As Occupancy Networks did (threshold
tuned on validation data), the level that maximises the mean IoU on ``--val-parts`` held-out
validation parts (partial scans, uniform queries) is chosen from a fixed ladder and recorded as
``iso_level``; inference meshes at that level. Test-split parts are never used for it.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from models.checkpoints import save_weights
from models.nets.config import NetConfig
from models.nets.occupancy import OccupancyNetwork
from models.versions import cpu_model

MAX_BYTES = 25 * 1024 * 1024


LEVELS: tuple[float, ...] = (0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5)


@torch.inference_mode()
def calibrate_level(
    net: OccupancyNetwork, config: NetConfig, val_dir: Path | None, val_parts: int, views: int = 1
) -> dict:
    """Mean validation IoU per level of ``LEVELS`` and the best level (ties: the lower level),
    for the field inference builds with ``views`` test-time views (1: the network's own forward
    on the validation batch).
    """
    from models.nets.occupancy_method import InferenceConfig, network_field
    from models.train.data import SampleConfig
    from models.train.occupancy import TrainConfig, build_val_batches

    cfg = TrainConfig(source="train-shards", val_dir=val_dir, val_parts=val_parts, val_seeds=(0, val_parts))
    batches = build_val_batches(cfg, config, SampleConfig(input_points=config.input_points))
    net.eval()
    ious: dict[float, list[float]] = {lv: [] for lv in LEVELS}
    for b in batches:
        if views == 1:
            p = torch.sigmoid(net(b.points, b.graph, b.queries, b.query_idx))
        else:
            field = network_field(
                net, b.points[0].numpy(), config.input_points, 0, config=InferenceConfig(views=views)
            )
            p = torch.from_numpy(field(b.queries[0].numpy()))[None]
        gt = b.labels > 0.5
        for lv in LEVELS:
            pred = p > lv
            union = (pred | gt).sum().item()
            ious[lv].append((pred & gt).sum().item() / union if union else 1.0)
    mean = {str(lv): float(sum(v) / len(v)) for lv, v in ious.items()}
    best = max(LEVELS, key=lambda lv: mean[str(lv)])
    return {"iso_level": best, "val_iou_by_level": mean, "val_parts": len(batches), "calibrated_views": views}


def recalibrate(
    checkpoint_dir: Path, views: int, val_dir: Path | None = Path("data/val"), val_parts: int = 16
) -> dict:
    """Calibrate the iso-level of shipped weights again for ``views`` test-time views; rewrites
    only the level fields of the record (the weights file and its hash are untouched).
    """
    from models.checkpoints import OCCUPANCY_RECORD, load_networks

    loaded = load_networks(Path(checkpoint_dir), "cpu")
    calibration = calibrate_level(loaded.occupancy, loaded.config, val_dir, val_parts, views)
    path = Path(checkpoint_dir) / OCCUPANCY_RECORD
    record = {**json.loads(path.read_text()), **calibration}
    path.write_text(json.dumps(record, indent=2) + "\n")
    return record


def export_run(
    run: Path,
    out: Path,
    which: str = "last.pt",
    val_dir: Path | None = Path("data/val"),
    val_parts: int = 16,
    views: int = 1,
) -> dict:
    """Write the weights of ``run/which`` into ``out`` with a calibrated iso-level; returns the record."""
    ck = torch.load(run / which, map_location="cpu", weights_only=False)
    config = NetConfig.from_dict(ck["net_config"])
    net = OccupancyNetwork(config)
    net.load_state_dict(ck["model"])
    calibration = calibrate_level(net, config, val_dir, val_parts, views)
    last = (
        torch.load(run / "last.pt", map_location="cpu", weights_only=False)
        if (run / "last.pt").exists()
        else {}
    )
    train_cfg = (
        json.loads((run / "config.json").read_text()).get("train", {})
        if (run / "config.json").exists()
        else {}
    )
    provenance = {
        "checkpoint": which,
        "step": ck.get("step"),
        "val_iou_at_0.5": ck.get("val_iou"),
        "run_steps_total": last.get("step"),
        "run_wall_s": last.get("wall_s"),
        "train_config": train_cfg,
        "machine": f"{cpu_model()}, {torch.get_num_threads()} torch threads",
        "torch": torch.__version__,
        **calibration,
    }
    record = save_weights(net, config, out, provenance=provenance)
    if record["bytes"] > MAX_BYTES:
        raise ValueError(f"weights are {record['bytes']} bytes, over the {MAX_BYTES} budget")
    return record


def _cli() -> None:
    import typer

    def main(
        run: Path = Path("runs/occ-light"),
        out: Path = Path("models/weights"),
        which: str = "last.pt",
        val_dir: Path = Path("data/val"),
        val_parts: int = 16,
        views: int = 1,
        recalibrate_only: bool = False,
    ) -> None:
        """Export run/which into out (occupancy.pt + occupancy.json) with an iso-level calibrated
        for ``views`` test-time views; with --recalibrate-only, calibrate the weights already in
        ``out`` again (record only).
        """
        if recalibrate_only:
            record = recalibrate(out, views, val_dir, val_parts)
        else:
            record = export_run(run, out, which, val_dir, val_parts, views)
        print(json.dumps(record, indent=2, default=str))

    typer.run(main)


if __name__ == "__main__":
    _cli()
