"""Robustness curves: how each method's metrics fall as noise, outliers and missing data grow.

    python -m bench.robustness --quick       # ~2-3 minutes on 2 cores: 1 part, 3 levels per axis
    python -m bench.robustness               # 2 parts, 4-5 levels per axis, the six main methods
    python -m bench.robustness --methods all # every registered method

Base input: the ``clean`` scan (four views, no noise) of test-split parts (``bench.quality``'s
inputs, same loader), subsampled to ``base_points`` points (seeded). Then exactly one of three
perturbations, each in units of the part's bounding-box diagonal ``d``:

- **noise**: isotropic Gaussian noise of standard deviation ``sigma x d`` on every point;
- **outliers**: points drawn uniformly in the bounding box padded by 10 % on each side, so that
  they make up ``share`` of the final cloud;
- **missing**: the ``fraction`` of points furthest along one fixed direction (+x+y+z, normalised)
  is removed: a whole side is unseen, as with a view nobody took (uniform thinning would only
  test density).

Every (input, method) runs through ``models.reconstruct.reconstruct`` with the part's CAD mesh as
``options.reference`` (``bench.quality.run_case``), so the metrics are the quality bench's:
unit-cube convention (Occupancy Networks), F-score at 1 % of the reference's longest side.
Writes ``bench/results/robustness.json`` and one plot per metric, ``docs/figures/robustness_<metric>.png``
(three panels, one line per method).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bench.env import FIGURES, RESULTS, publish, pyplot, stamp
from bench.quality import Case, QualityConfig, _method_names, run_case, synthetic_cases
from models.structures import PointCloud

OUT = RESULTS / "robustness.json"
#: the metrics that get a plot each (keys of ``bench.quality.run_case`` rows)
PLOT_METRICS = ("cd_l1", "f@1%", "nc", "iou", "watertight")
AXES = ("noise", "outliers", "missing")
AXIS_LABELS = {
    "noise": "noise sigma (share of bbox diagonal)",
    "outliers": "outlier share of the cloud",
    "missing": "missing fraction (one side cut away)",
}


@dataclass(frozen=True)
class RobustnessConfig:
    """Levels per axis, inputs and methods of one run."""

    parts: tuple[int, ...] = (3, 11)
    """test-split part indices (flange, housing)"""
    noise: tuple[float, ...] = (0.0, 0.002, 0.005, 0.01, 0.02)
    """Gaussian sigma as a share of the bounding-box diagonal"""
    outliers: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1, 0.2)
    """outlier share of the final cloud"""
    missing: tuple[float, ...] = (0.0, 0.2, 0.4, 0.6)
    """share of points removed from one side"""
    base_points: int = 20_000
    """the clean scan is subsampled to this many points first"""
    methods: tuple[str, ...] | None = None
    """None: every registered method"""
    resolution: int = 128
    metric_points: int = 50_000
    seed: int = 0


QUICK = RobustnessConfig(
    parts=(3,),
    noise=(0.0, 0.005, 0.02),
    outliers=(0.0, 0.05, 0.2),
    missing=(0.0, 0.3, 0.6),
    base_points=6_000,
    resolution=64,
    metric_points=10_000,
)
#: the product's methods; the ablations and c2r3d-adaptive are variants of c2r3d-nocomplete /
#: c2r3d compared in bench.quality, and would add 40 % to the run for lines on top of their parents
MAIN_METHODS = ("c2r3d", "c2r3d-nocomplete", "poisson", "ball-pivoting", "alpha", "implicit-hoppe")
FULL = RobustnessConfig(methods=MAIN_METHODS)

#: the direction along which "missing" removes points
CUT_DIRECTION = np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)


def perturb(cloud: PointCloud, axis: str, level: float, seed: int) -> PointCloud:
    """Cloud (N, 3) -> the perturbed cloud (see the module docstring); ``level`` 0 returns it as is."""
    if level == 0:
        return cloud
    pts = np.asarray(cloud.points, np.float64)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    rng = np.random.default_rng([seed, AXES.index(axis), int(level * 1e6)])
    if axis == "noise":
        return cloud.with_points((pts + rng.normal(0.0, level * diag, pts.shape)).astype(np.float32))
    if axis == "outliers":
        n_out = int(round(level * len(pts) / (1.0 - level)))
        pad = 0.1 * (hi - lo)
        extra = rng.uniform(lo - pad, hi + pad, size=(n_out, 3))
        merged = replace(
            cloud.with_points(np.concatenate([pts, extra]).astype(np.float32)),
            scanner_positions=cloud.scanner_positions,
        )
        if cloud.scan_index is not None:
            views = max(int(cloud.scan_index.max()) + 1, 1)
            merged = replace(
                merged,
                scan_index=np.concatenate([cloud.scan_index, rng.integers(views, size=n_out)]).astype(
                    np.int32
                ),
            )
        return merged
    if axis == "missing":
        along = pts @ CUT_DIRECTION
        keep = along <= np.quantile(along, 1.0 - level)
        return cloud.select(keep)
    raise ValueError(f"unknown axis {axis!r}")


def base_cases(config: RobustnessConfig) -> list[Case]:
    """The clean scans of ``config.parts``, subsampled to ``base_points``."""
    cases = synthetic_cases(QualityConfig(parts=config.parts, presets=("clean",), samples=False))
    out = []
    for c in cases:
        cloud = c.cloud
        if len(cloud) > config.base_points:
            pick = np.random.default_rng(config.seed).choice(len(cloud), config.base_points, replace=False)
            cloud = cloud.select(np.sort(pick))
        out.append(replace(c, cloud=cloud))
    return out


def evaluate(config: RobustnessConfig, progress=print) -> dict:
    t0 = time.perf_counter()
    run_stamp = stamp()
    qconfig = QualityConfig(
        methods=config.methods, resolution=config.resolution, metric_points=config.metric_points
    )
    methods = _method_names(qconfig)
    rows = []
    for case in base_cases(config):
        # level 0 is shared by the three axes: run it once, report it on each
        clean_rows = {}
        for axis in AXES:
            for level in getattr(config, axis):
                for method in methods:
                    if level == 0 and method in clean_rows:
                        row = dict(clean_rows[method])
                    else:
                        cloud = perturb(case.cloud, axis, level, config.seed)
                        row = run_case(replace(case, cloud=cloud, group=axis), method, qconfig)
                        if level == 0:
                            clean_rows[method] = row
                    row.update(axis=axis, level=float(level), group=axis)
                    rows.append(row)
                    progress(
                        f"{case.name:<14} {axis:<9} {level:<6g} {method:<18} {row['status']:<20} "
                        + (
                            f"F@1%={row['f@1%']:.3f} CD-L1={row['cd_l1']:.4f}"
                            if row["status"] == "ok"
                            else ""
                        )
                    )
    return {
        "bench": "robustness",
        **run_stamp,
        "load_average_after": stamp()["load_average"],
        "wall_seconds": time.perf_counter() - t0,
        "config": {
            "parts": list(config.parts),
            "levels": {a: list(getattr(config, a)) for a in AXES},
            "base_points": config.base_points,
            "methods": methods,
            "resolution": config.resolution,
            "metric_points": config.metric_points,
        },
        "convention": "unit cube of the reference (Occupancy Networks); levels in shares of the bbox diagonal",
        "baseline": "screened Poisson (poisson), same inputs, same run",
        "rows": rows,
        "curves": curves(rows),
    }


def curves(rows: list[dict]) -> dict:
    """``{axis: {method: {metric: [(level, mean or None), ...]}}}`` (means over parts, ok rows)."""
    out: dict = {}
    for axis in AXES:
        mine = [r for r in rows if r["axis"] == axis]
        levels = sorted({r["level"] for r in mine})
        out[axis] = {}
        for method in dict.fromkeys(r["method"] for r in mine):
            out[axis][method] = {}
            for metric in PLOT_METRICS:
                pts = []
                for lv in levels:
                    vals = [
                        float(r[metric])
                        for r in mine
                        if r["method"] == method
                        and r["level"] == lv
                        and r["status"] == "ok"
                        and r.get(metric) is not None
                    ]
                    pts.append([lv, float(np.mean(vals)) if vals else None])
                out[axis][method][metric] = pts
    return out


def markdown(result: dict, metric: str = "f@1%") -> str:
    """One table per axis for ``metric`` (levels as columns, methods as rows), plus CD-L1."""
    parts = []
    for m in (metric, "cd_l1"):
        for axis, by_method in result["curves"].items():
            levels = [lv for lv, _ in next(iter(by_method.values()))[m]] if by_method else []
            lines = [
                f"| {m} vs {AXIS_LABELS[axis]} | " + " | ".join(f"{lv:g}" for lv in levels) + " |",
                "|" + "---|" * (len(levels) + 1),
            ]
            for method, series in by_method.items():
                cells = [
                    "–" if v is None else (f"{v:.4f}" if m == "cd_l1" else f"{v:.3f}") for _, v in series[m]
                ]
                if all(v is None for _, v in series[m]):
                    status = {r["status"] for r in result["rows"] if r["method"] == method}
                    cells = [", ".join(sorted(status))] + [""] * (len(levels) - 1)
                lines.append(f"| {method} | " + " | ".join(cells) + " |")
            parts.append("\n".join(lines))
    return "\n\n".join(parts)


def plots(result: dict, figures: Path = FIGURES, stem: str = "robustness") -> list[Path]:
    """One PNG per metric: three panels (noise, outliers, missing), one line per method."""
    plt = pyplot()
    figures.mkdir(parents=True, exist_ok=True)
    paths = []
    for metric in PLOT_METRICS:
        fig, axes = plt.subplots(1, 3, figsize=(14, 4))
        drawn = False
        for ax, axis in zip(axes, AXES, strict=True):
            for method, series in result["curves"].get(axis, {}).items():
                xs = [lv for lv, v in series[metric] if v is not None]
                ys = [v for _, v in series[metric] if v is not None]
                if xs:
                    ax.plot(xs, ys, marker="o", label=method)
                    drawn = True
            ax.set_xlabel(AXIS_LABELS[axis])
            ax.set_ylabel(metric)
            ax.grid(alpha=0.3)
        if not drawn:
            plt.close(fig)
            continue
        axes[0].legend(fontsize=8)
        fig.suptitle(
            f"{metric} under perturbation (unit-cube convention, mean over parts); commit {result.get('commit')}",
            fontsize=10,
        )
        fig.tight_layout()
        path = figures / f"{stem}_{metric.replace('%', 'pct').replace('@', '_at_')}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--methods", help="comma-separated method names, or 'all' (default: MAIN_METHODS)")
    parser.add_argument("--parts", help="comma-separated test-split indices")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--figures", type=Path, default=FIGURES)
    args = parser.parse_args(argv)
    config = QUICK if args.quick else FULL
    if args.methods == "all":
        config = replace(config, methods=None)
    elif args.methods:
        config = replace(config, methods=tuple(args.methods.split(",")))
    if args.parts:
        config = replace(config, parts=tuple(int(x) for x in args.parts.split(",")))
    result = evaluate(config)
    return publish(result, args, plots, markdown)


if __name__ == "__main__":
    main()
