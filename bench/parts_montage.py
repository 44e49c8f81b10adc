"""Draw docs/parts.png: every part family next to one of its virtual scans.

    python -m bench.parts_montage [--seed 3000000] [--preset tripod-2-views] [--out docs/parts.png]

Off-screen (matplotlib Agg). The part is shaded by its face normals; the scan is coloured by the
scanner position that saw each point (outliers grey, floor returns light brown).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import typer
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from models.data.parts import FAMILIES, make_part
from models.data.scanner import scan_mesh_detailed

VIEW = {"elev": 28, "azim": -55}
SCAN_COLOURS = np.array([[0.12, 0.47, 0.71], [0.84, 0.15, 0.16], [0.17, 0.63, 0.17], [0.58, 0.40, 0.74]])


def _frame(ax, lo, hi) -> None:
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(max(lo[2], c[2] - r), max(lo[2], c[2] - r) + 2 * r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(**VIEW)
    ax.set_axis_off()


def draw(out: Path, seed_base: int, preset: str) -> None:
    names = list(FAMILIES)
    cols = 4  # families per row, each takes two panels
    rows = (len(names) + cols - 1) // cols
    fig = plt.figure(figsize=(4.2 * cols * 2 / 2, 2.3 * rows), dpi=110)
    light = np.array([0.4, -0.5, 0.77])
    light /= np.linalg.norm(light)
    for i, name in enumerate(names):
        mesh = make_part(name, seed_base + i)
        scan = scan_mesh_detailed(mesh, preset, seed_base + i)
        lo, hi = mesh.bounds
        ax = fig.add_subplot(rows, 2 * cols, 2 * i + 1, projection="3d")
        shade = 0.35 + 0.65 * np.clip(mesh.face_normals @ light, 0, 1)
        colours = np.column_stack([0.55 * shade, 0.62 * shade, 0.72 * shade, np.ones_like(shade)])
        ax.add_collection3d(
            Poly3DCollection(mesh.triangles, facecolors=colours, edgecolors="none", antialiased=False)
        )
        _frame(ax, lo, hi)
        ext = mesh.extents
        ax.set_title(f"{name}\n{ext[0]:.0f} x {ext[1]:.0f} x {ext[2]:.0f} mm", fontsize=8)
        ax = fig.add_subplot(rows, 2 * cols, 2 * i + 2, projection="3d")
        p = scan.cloud.points
        col = SCAN_COLOURS[scan.cloud.scan_index % len(SCAN_COLOURS)]
        col[scan.is_floor] = (0.8, 0.7, 0.55)
        col[scan.is_outlier] = (0.5, 0.5, 0.5)
        keep = np.random.default_rng(0).permutation(len(p))[:6000]
        ax.scatter(p[keep, 0], p[keep, 1], p[keep, 2], s=0.3, c=col[keep], depthshade=False, linewidths=0)
        _frame(ax, lo, hi)
        ax.set_title(f"{preset}: {len(p)} pts", fontsize=8)
    fig.suptitle(f"C2R3D synthetic parts (seeds {seed_base}+i) and one virtual scan each", fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def main(
    seed: Annotated[int, typer.Option(help="seed of the first family; +1 per family")] = 3_000_000,
    preset: Annotated[str, typer.Option(help="scanner preset of the scans shown")] = "tripod-2-views",
    out: Annotated[Path, typer.Option(help="image to write")] = Path("docs/parts.png"),
) -> None:
    draw(out, seed, preset)


if __name__ == "__main__":
    typer.run(main)
