"""Loss and validation-IoU curves of a training run, from its ``log.jsonl``.

python -m bench.plot_training --run runs/occ-light --out docs/training_loss.png
python -m bench.plot_training --run runs/grid_prior3 --out docs/figures/grid_prior_training.png

The occupancy network's log has ``kind`` train / val rows; the grid prior's
(``models.train.grid_prior``) has one row per validation with ``val_iou`` and the val set's
``implicit-hoppe`` reference ``val_hoppe_iou``, plotted beside it.
"""

from __future__ import annotations

import json
from pathlib import Path


def read_log(run: Path) -> tuple[list[dict], list[dict]]:
    train, val = [], []
    for line in (run / "log.jsonl").read_text().splitlines():
        e = json.loads(line)
        if "val_iou" in e:  # a grid prior row: its training loss and its validation together
            train.append({"step": e["step"], "loss": e["loss"], "wall_s": e["seconds"], "batch": True})
            val.append({"step": e["step"], "iou": e["val_iou"], "reference": e.get("val_hoppe_iou")})
        elif e.get("kind") == "train":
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
    single = bool(train) and train[0].get("batch")
    ax[0].set_ylabel(
        "BCE (training batch at each validation)" if single else "BCE (training, mean per log interval)"
    )
    ax[0].set_yscale("log")
    ax[0].grid(alpha=0.3)
    ax[1].plot([e["step"] for e in val], [e["iou"] for e in val], "o-", ms=3, label="network")
    reference = [e for e in val if e.get("reference") is not None]
    if reference:
        ax[1].plot(
            [e["step"] for e in reference], [e["reference"] for e in reference], "--", label="implicit-hoppe"
        )
        ax[1].legend()
        ax[1].set_ylabel("val query IoU (level 0.5)")
    else:
        ax[1].set_ylabel("val IoU at level 0.5 (6 val parts, partial scans)")
    ax[1].set_xlabel("step")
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
