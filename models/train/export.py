"""Export a training run's best weights as a shippable checkpoint directory.

    python -m models.train.export --run runs/occ-light --out models/weights

Reads ``best.pt`` (weights with the best validation IoU) and ``last.pt`` / ``log.jsonl`` for
provenance, writes ``occupancy.pt`` + ``occupancy.json`` (SHA-256, config, steps, wall time,
validation IoU, machine) through ``models.checkpoints.save_weights``.
"""

from __future__ import annotations

import json
import platform
import subprocess
from pathlib import Path

import torch

from models.checkpoints import save_weights
from models.nets.config import NetConfig
from models.nets.occupancy import OccupancyNetwork

MAX_BYTES = 25 * 1024 * 1024


def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return platform.processor()
    for line in out.splitlines():
        if line.startswith("Model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def export_run(run: Path, out: Path, which: str = "best.pt") -> dict:
    """Write the weights of ``run/which`` into ``out``; returns the hash record."""
    ck = torch.load(run / which, map_location="cpu", weights_only=False)
    config = NetConfig.from_dict(ck["net_config"])
    net = OccupancyNetwork(config)
    net.load_state_dict(ck["model"])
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
        "val_iou": ck.get("val_iou"),
        "run_steps_total": last.get("step"),
        "run_wall_s": last.get("wall_s"),
        "train_config": train_cfg,
        "machine": f"{cpu_model()}, {torch.get_num_threads()} torch threads",
        "torch": torch.__version__,
    }
    record = save_weights(net, config, out, provenance=provenance)
    if record["bytes"] > MAX_BYTES:
        raise ValueError(f"weights are {record['bytes']} bytes, over the {MAX_BYTES} budget")
    return record


def _cli() -> None:
    import typer

    def main(
        run: Path = Path("runs/occ-light"), out: Path = Path("models/weights"), which: str = "best.pt"
    ) -> None:
        """Export run/which into out (occupancy.pt + occupancy.json)."""
        print(json.dumps(export_run(run, out, which), indent=2, default=str))

    typer.run(main)


if __name__ == "__main__":
    _cli()
