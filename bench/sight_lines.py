"""Lines of sight: how much of the true solid they carve (must be ~0) and how fast they are.

    python -m bench.sight_lines --quick     # 2 synthetic parts x 5 presets + 3 real meshes x 2 presets
    python -m bench.sight_lines             # 16 test parts x 5 presets + 16 real meshes x 5 presets
    python -m bench.sight_lines --no-return-rays --out bench/results/sight_lines_misses.json
                                            # the same with the sweeps' no-return rays (misses)
    python -m bench.sight_lines --no-return-rays --no-return-gap 3 --out ...   # a narrower gap

For every input with scanner poses (the synthetic test split's first scans, scanned again so that
they carry the sweep's no-return directions, floor returns removed, in mm; the real-mesh set of
``bench.real_meshes`` with poses, in metres), lines of sight are built
from the scan (``models.preprocess.sight.build_sight_lines``) in the scan's frame and every point
of a ``--lattice``^3 grid over the reference's bounding box (grown by 15 % per side) is labelled.
Reported per input: ``carved`` = the share of the grid points inside the reference solid that are
labelled free (the conservativeness check: at most 0.1 % is the bound), ``free_outside`` = the share of
the points outside it that are free (how much the constraint says), and the seconds to build the
range images and to label a 128^3 grid. Writes ``bench/results/sight_lines.json``.

The quality effect of the constraint on each method is measured by ``bench.real_meshes`` and
``bench.quality`` with ``--sight-lines auto,off`` (``scripts/sight_benches.sh``).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench.env import FIGURES, RESULTS, publish
from bench.quality import QualityConfig, synthetic_cases
from bench.real_meshes import DATA_ROOT, QUICK_MESHES, REAL_PRESETS, real_cases

OUT = RESULTS / "sight_lines.json"


def _lattice(lo: np.ndarray, hi: np.ndarray, n: int, pad: float = 0.15) -> np.ndarray:
    grow = pad * (hi - lo)
    axes = [np.linspace(lo[i] - grow[i], hi[i] + grow[i], n) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)


def measure(case, lattice: int, config=None) -> dict:
    """One input's carved share, free share and timings (``config``: a ``SightConfig``)."""
    import trimesh

    from models.preprocess.sight import FREE, SightConfig, build_sight_lines

    row = {"case": case.name, "group": case.group, "family": case.family, "points": len(case.cloud)}
    t0 = time.perf_counter()
    sight = build_sight_lines(case.cloud, config or SightConfig())
    row["build_seconds"] = time.perf_counter() - t0
    if sight is None:
        row["status"] = "no usable poses"
        return row
    ref = trimesh.Trimesh(case.reference.vertices, case.reference.faces, process=False)
    lo, hi = ref.bounds
    grid = _lattice(lo, hi, lattice)
    inside = ref.contains(grid)
    labels = sight.classify(grid)
    free = labels == FREE
    row["carved"] = float(free[inside].mean()) if inside.any() else None
    row["free_outside"] = float(free[~inside].mean())
    timing_grid = _lattice(lo, hi, 128)
    t0 = time.perf_counter()
    sight.free(timing_grid)
    row["free_128_seconds"] = time.perf_counter() - t0
    row["views"] = len(sight.views)
    row["no_return_bins"] = sum(v.no_return_bins for v in sight.views)
    row["empty_ray_bins"] = sum(v.empty_ray_bins for v in sight.views)
    row["status"] = "ok"
    return row


def summarise(rows: list[dict]) -> dict:
    out: dict = {}
    for r in rows:
        out.setdefault(r["group"], []).append(r)
    summary = {}
    for group, rs in out.items():
        ok = [r for r in rs if r["status"] == "ok"]
        summary[group] = {
            "inputs": len(rs),
            "ok": len(ok),
            "carved_mean": float(np.mean([r["carved"] for r in ok])) if ok else None,
            "carved_max": float(np.max([r["carved"] for r in ok])) if ok else None,
            "free_outside_mean": float(np.mean([r["free_outside"] for r in ok])) if ok else None,
            "build_seconds_mean": float(np.mean([r["build_seconds"] for r in ok])) if ok else None,
            "free_128_seconds_mean": float(np.mean([r["free_128_seconds"] for r in ok])) if ok else None,
            "points_mean": float(np.mean([r["points"] for r in ok])) if ok else None,
        }
    return summary


def markdown(result: dict) -> str:
    lines = [
        "| set / preset | inputs | carved share of the solid, mean | max | free share outside the solid | "
        "build s | label 128^3 s | points |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for group, s in result["by_group"].items():
        if not s["ok"]:
            lines.append(f"| {group} | {s['inputs']} | no usable poses |  |  |  |  |  |")
            continue
        lines.append(
            f"| {group} | {s['ok']}/{s['inputs']} | {s['carved_mean']:.5%} | {s['carved_max']:.4%} | "
            f"{s['free_outside_mean']:.3f} | {s['build_seconds_mean']:.3f} | {s['free_128_seconds_mean']:.2f} | "
            f"{s['points_mean']:.0f} |"
        )
    return "\n".join(lines)


def plots(result: dict, figures: Path, stem: str) -> list[Path]:
    return []


def main(argv: list[str] | None = None) -> dict:
    from bench.env import stamp

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--lattice", type=int, default=64, help="grid points per axis for the carve check")
    parser.add_argument("--data-root", type=Path, default=DATA_ROOT)
    parser.add_argument(
        "--no-return-rays",
        action="store_true",
        help="a sweep's no-return directions far from every return are empty along the whole ray",
    )
    parser.add_argument(
        "--no-return-gap",
        type=float,
        default=None,
        help="with --no-return-rays: bins from every return a no-return must lie (default: SightConfig's)",
    )
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--figures", type=Path, default=FIGURES)
    args = parser.parse_args(argv)
    run_stamp = stamp()
    t0 = time.perf_counter()
    parts = (0, 9) if args.quick else tuple(range(16))
    synthetic = [
        replace(c, group=f"synthetic {c.group}")
        for c in synthetic_cases(QualityConfig(parts=parts, samples=False, rescan=True))
    ]
    presets = ("tripod-2", "single-view") if args.quick else tuple(REAL_PRESETS)
    real, missing = real_cases(QUICK_MESHES if args.quick else None, presets, (True,), args.data_root)
    real = [replace(c, group=f"real {c.group}") for c in real]
    from models.preprocess.sight import SightConfig

    config = SightConfig(no_return_rays=args.no_return_rays)
    if args.no_return_gap is not None:
        config = replace(config, no_return_gap_bins=args.no_return_gap)
    rows = []
    for case in synthetic + real:
        row = measure(case, args.lattice, config)
        rows.append(row)
        carved = row.get("carved")
        print(
            f"{row['group']:<28} {row['case']:<22} {row['status']:<8}"
            + (f" carved {carved:.5%} free outside {row['free_outside']:.3f}" if carved is not None else "")
        )
    result = {
        "bench": "sight_lines",
        **run_stamp,
        "wall_seconds": time.perf_counter() - t0,
        "config": {
            "lattice": args.lattice,
            "parts": list(parts),
            "missing_meshes": missing,
            "no_return_rays": args.no_return_rays,
            "no_return_gap_bins": config.no_return_gap_bins,
        },
        "convention": "shares of grid points over the reference's bounding box grown 15 % per side; "
        "synthetic parts in mm, real meshes in metres; seconds on this machine",
        "rows": rows,
        "by_group": summarise(rows),
    }
    return publish(result, args, plots, markdown)


if __name__ == "__main__":
    main()
