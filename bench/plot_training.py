"""Loss and validation-IoU curves of a training run, from its ``log.jsonl``.

python -m bench.plot_training --run runs/occ-light --out docs/training_loss.png
"""

from __future__ import annotations

import json
from pathlib import Path


def read_log(run: Path) -> tuple[list[dict], list[dict]]:
    train, val = [], []
    for line in (run / "log.jsonl").read_text().splitlines():
        e = json.loads(line)
        if e.get("kind") == "train":
            train.append(e)
        elif e.get("kind") == "val":
            val.append(e)
    return train, val


def main(run: Path = Path("runs/occ-light"), out: Path = Path("docs/training_loss.png")) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train, val = read_log(run)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot([e["step"] for e in train], [e["loss"] for e in train], lw=1)
    ax[0].set_xlabel("step")
    ax[0].set_ylabel("BCE (training, mean per log interval)")
    ax[0].set_yscale("log")
    ax[0].grid(alpha=0.3)
    ax[1].plot([e["step"] for e in val], [e["iou"] for e in val], "o-")
    ax[1].set_xlabel("step")
    ax[1].set_ylabel("val IoU at level 0.5 (6 val parts, partial scans)")
    ax[1].grid(alpha=0.3)
    fig.suptitle(
        f"{run.name}: {train[-1]['step'] if train else 0} steps, {train[-1]['wall_s'] / 3600 if train else 0:.2f} h"
    )
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    import typer

    typer.run(main)
