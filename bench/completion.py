"""Stage 1 measured on the synthetic test split, same inputs for every variant, one run:

1. **completion** per scan preset: Chamfer distances to the complete part for the partial scan
   itself, the raw network output, and the completed cloud of three variants of
   ``models.completion.complete``: ``unfiltered`` (no outlier filter, at most 3000 points: the
   behaviour before the filter), ``fixed`` (the filter, at most 3000 points: ``c2r3d``) and
   ``adaptive`` (the filter, a count that follows the part: ``c2r3d-adaptive``);
2. **reconstruction** (``--reconstruct N`` test parts, every preset): ``c2r3d`` with completion
   on, ``c2r3d-adaptive`` (on), ``c2r3d-nocomplete`` (the occupancy network alone on the
   partial scan) and ``poisson`` through ``models.reconstruct.reconstruct`` against the ground-truth
   mesh: CD-L1, F-score@1 %, normal consistency, IoU (unit cube of the reference), seconds per
   stage.

    python -m bench.completion [--limit 32] [--pairs-per-preset 1] [--reconstruct 4] [--resolution 64]
    python -m bench completion --quick    # 4 parts, no meshes, into bench/results/quick/

Inputs: for each test shard (``data/test``, first ``--limit``) and preset, the first
``--pairs-per-preset`` scans, floor returns dropped (the scene stage separates the object from
the floor), then the pipeline's default ``clean`` and unit-sphere normalisation
(``models.completion.data.prepare_observed``): the full cleaned cloud, as the pipeline hands it
to the method. Completion distances are in that unit-sphere frame against 8192 samples of the
complete surface; CD-L1 = 0.5 (mean d(a->b) + mean d(b->a)), CD-L2 = mean d^2 + mean d^2
(x 10^4, as FMPNet and PCN report it; their clouds are normalised differently, so the numbers
are not comparable to FMPNet's 15.96 on 3D-EPN). The true coverage is the share of the complete
surface within ``TRUE_COVERAGE_TAU`` of the scan.

Writes ``bench/results/completion.json`` (tables as flat rows for ``bench/report.py``, per-scan
rows under ``details``), the figure ``docs/figures/completion_presets.png``, and prints the
markdown tables of docs/completion.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from bench.env import FIGURES, RESULTS, machine_line, publish, pyplot, stamp
from models.checkpoints import DEFAULT_CHECKPOINT_DIR
from models.completion.complete import (
    CompletionOptions,
    chamfer,
    complete,
    outlier_mask,
    surface_coverage,
    use_completion,
)
from models.completion.data import prepare_observed
from models.completion.method import ADAPTIVE_OPTIONS, DEFAULT_OPTIONS
from models.nets.completion import load_completion
from models.ops.knn import knn

#: unit-sphere distance within which a complete-surface sample counts as seen
TRUE_COVERAGE_TAU = 0.05
PRESETS = ("single-view", "tripod-2-views", "noisy", "tripod-4-views", "clean")
#: complete-surface samples per part for the Chamfer distances
N_COMPLETE = 8192
#: the completion variants compared on the same inputs
VARIANTS: dict[str, CompletionOptions] = {
    "unfiltered": CompletionOptions(outlier_factor=None),
    "fixed": DEFAULT_OPTIONS,
    "adaptive": ADAPTIVE_OPTIONS,
}
#: (method, completion mode) of the reconstruction comparison
#: (``completion=auto`` is not rerun here: its decision, ``use_completion``, is recorded for every
#: scan of the completion table, and when it says "use" the mesh is the one of ``on``)
RECONSTRUCTIONS = (
    ("c2r3d", "on"),
    ("c2r3d-adaptive", "on"),
    ("c2r3d-nocomplete", "off"),
    ("poisson", "off"),
)
RECON_METRICS = ("chamfer_l1", "fscore@0.01", "normal_consistency", "iou")


def scans(shards: list[Path], per_preset: int):
    """(shard, part, preset, scan index, scan) for every selected scan."""
    from models.data.dataset import load_part

    for shard in shards:
        part = load_part(shard)
        for preset in PRESETS:
            for j, scan in enumerate(part.scans.get(preset, [])[:per_preset]):
                yield shard, part, preset, j, scan


def true_outliers(scan, observed: np.ndarray, center: np.ndarray, scale: float) -> np.ndarray:
    """(M,) bool: which cleaned, normalised points are the scanner's synthetic outliers (matched by
    their exact mm coordinates: ``clean`` keeps points unchanged, it only drops rows).
    """
    bad = scan.points[scan.is_outlier & ~scan.is_floor].astype(np.float64)
    if not len(bad):
        return np.zeros(len(observed), dtype=bool)
    back = np.asarray(observed, dtype=np.float64) / scale + center
    d = knn(back.astype(np.float32), bad.astype(np.float32), 1).dists[:, 0]
    return d < 1e-3  # mm; scan points are float32 mm, the round trip through the unit frame is exact to ~1e-5


def outlier_check(observed: np.ndarray, is_outlier: np.ndarray, gt: np.ndarray) -> dict:
    """The filter of ``complete`` against the scanner's ground truth: outliers ``clean`` left, those
    the filter leaves, inliers it drops, and how far the left ones are from the true surface.
    """
    keep = outlier_mask(observed, DEFAULT_OPTIONS.outlier_k, DEFAULT_OPTIONS.outlier_factor)
    left = observed[is_outlier & keep]
    return {
        "true_outliers_after_clean": int(is_outlier.sum()),
        "true_outliers_after_filter": int(len(left)),
        "inliers_dropped_by_filter": int((~is_outlier & ~keep).sum()),
        "left_outlier_distance_max": float(knn(left, gt, 1).dists[:, 0].max()) if len(left) else 0.0,
    }


def completion_rows(weights: Path, shards: list[Path], per_preset: int) -> list[dict]:
    model, _ = load_completion(weights)
    rows = []
    for shard, part, preset, j, scan in scans(shards, per_preset):
        observed, center, scale = prepare_observed(scan.points[~scan.is_floor])
        is_outlier = true_outliers(scan, observed, center, scale)
        pick = np.random.default_rng(int(part.seed)).choice(
            len(part.surface_points), N_COMPLETE, replace=False
        )
        gt = ((part.surface_points[pick].astype(np.float64) - center) * scale).astype(np.float32)
        row = {
            "part": shard.name,
            "family": part.family,
            "preset": preset,
            "scan": j,
            "observed_points": len(observed),
            "partial": chamfer(observed, gt),
            "true_coverage": surface_coverage(gt, observed, TRUE_COVERAGE_TAU),
        }
        row.update(outlier_check(observed, is_outlier, gt))
        for name, options in VARIANTS.items():
            t0 = time.perf_counter()
            out = complete(model, observed, options, seed=0)
            seconds = time.perf_counter() - t0
            if name == "fixed":
                row["network"] = chamfer(out.predicted, gt)
                row["auto_uses_completion"] = use_completion(out, options)
            row[name] = {
                **chamfer(out.points, gt),
                "points": len(out.points),
                "inferred": out.n_inferred,
                "outliers_removed": out.outliers,
                "coverage_estimate": out.coverage,
                "noise_estimate": out.noise,
                "passes": out.passes,
                "seconds": seconds,
            }
        rows.append(row)
    return rows


def summarise_completion(rows: list[dict]) -> list[dict]:
    """One flat row per preset (means over its scans)."""
    out = []
    for preset in PRESETS:
        r = [x for x in rows if x["preset"] == preset]
        if not r:
            continue

        def mean(key, metric, r=r):
            return float(np.mean([x[key][metric] for x in r]))

        row = {"preset": preset, "scans": len(r)}
        for key in ("partial", "network", *VARIANTS):
            row[f"cd_l1 {key}"] = round(mean(key, "cd_l1"), 4)
        for key in ("partial", "network", *VARIANTS):
            row[f"cd_l2x1e4 {key}"] = round(1e4 * mean(key, "cd_l2"), 1)
        for key in VARIANTS:
            row[f"better {key}"] = round(
                float(np.mean([x[key]["cd_l1"] < x["partial"]["cd_l1"] for x in r])), 2
            )
        row["auto uses completion"] = f"{sum(x['auto_uses_completion'] for x in r)}/{len(r)}"
        row["coverage est."] = round(mean("fixed", "coverage_estimate"), 2)
        row["true coverage"] = round(float(np.mean([x["true_coverage"] for x in r])), 2)
        row["noise est."] = round(mean("fixed", "noise_estimate"), 3)
        row["noise est. min"] = round(float(np.min([x["fixed"]["noise_estimate"] for x in r])), 3)
        row["noise est. max"] = round(float(np.max([x["fixed"]["noise_estimate"] for x in r])), 3)
        row["outliers removed"] = round(mean("fixed", "outliers_removed"), 1)
        for key in ("true_outliers_after_clean", "true_outliers_after_filter", "inliers_dropped_by_filter"):
            row[key.replace("_", " ")] = round(float(np.mean([x[key] for x in r])), 1)
        row["left outlier dist max"] = round(float(np.max([x["left_outlier_distance_max"] for x in r])), 3)
        out.append(row)
    return out


def split_completion(summary: list[dict]) -> dict[str, list[dict]]:
    """The per-preset summary as three tables narrow enough for docs/benchmarks.md: Chamfer
    (``completion_per_preset``), the estimates behind ``auto`` (``completion_estimates``) and the
    outlier filter against the ground truth (``outlier_filter``).
    """

    def pick(row: dict, test) -> dict:
        return {"preset": row["preset"], **{k: v for k, v in row.items() if k != "preset" and test(k)}}

    return {
        "completion_per_preset": [pick(r, lambda k: k == "scans" or k.startswith("cd_")) for r in summary],
        "completion_estimates": [
            pick(r, lambda k: k.startswith(("better", "auto", "coverage", "true coverage", "noise")))
            for r in summary
        ],
        "outlier_filter": [pick(r, lambda k: "outlier" in k or "inliers" in k) for r in summary],
    }


def summarise_density(rows: list[dict]) -> list[dict]:
    """Fixed against adaptive density per preset: points, Chamfer, seconds."""
    out = []
    for preset in PRESETS:
        r = [x for x in rows if x["preset"] == preset]
        for key in ("fixed", "adaptive"):
            if not r:
                continue
            pts = [x[key]["points"] for x in r]
            out.append(
                {
                    "preset": preset,
                    "density": key,
                    "scans": len(r),
                    "points mean": round(float(np.mean(pts)), 0),
                    "points min": int(np.min(pts)),
                    "points max": int(np.max(pts)),
                    "scan points mean": round(float(np.mean([x["observed_points"] for x in r])), 0),
                    "passes mean": round(float(np.mean([x[key]["passes"] for x in r])), 2),
                    "cd_l1": round(float(np.mean([x[key]["cd_l1"] for x in r])), 4),
                    "cd_l2x1e4": round(1e4 * float(np.mean([x[key]["cd_l2"] for x in r])), 1),
                    "s/cloud": round(float(np.mean([x[key]["seconds"] for x in r])), 2),
                }
            )
    return out


def reconstruction_rows(shards: list[Path], resolution: int) -> list[dict]:
    from models.pipeline import ReconstructOptions
    from models.reconstruct import reconstruct
    from models.structures import Mesh

    rows = []
    for shard, part, preset, _, scan in scans(shards, 1):
        ref = Mesh(vertices=part.mesh_vertices, faces=part.mesh_faces.astype(np.int64), units="mm")
        cloud = scan.to_cloud().select(~scan.is_floor)
        for method, mode in RECONSTRUCTIONS:
            opts = ReconstructOptions(
                method=method, completion=mode, resolution=resolution, reference=ref, metric_points=20_000
            )
            row = {"part": shard.name, "preset": preset, "method": method, "completion": mode}
            t0 = time.perf_counter()
            try:
                res = reconstruct(cloud, opts)
            except Exception as e:  # a failure is a result here, recorded with its type
                rows.append({**row, "error": f"{type(e).__name__}: {e}"})
                continue
            m = res.metrics
            ref_m = m.get("reference", m)
            info = m.get("completion") or {}
            rows.append(
                {
                    **row,
                    "seconds": time.perf_counter() - t0,
                    "timings": res.timings,
                    **{k: ref_m.get(k) for k in RECON_METRICS},
                    "completion_used": info.get("used"),
                    "completed_points": len(res.completed) if res.completed is not None else None,
                    "noise_estimate": info.get("noise_estimate"),
                    "completion_seconds": info.get("seconds"),
                    "observed_surface_share": (m.get("provenance") or {}).get("observed_surface_share"),
                }
            )
    return rows


def summarise_reconstruction(rows: list[dict]) -> list[dict]:
    """One flat row per (preset, method, mode): mean metrics over parts, seconds per stage."""
    out = []
    for preset in PRESETS:
        for method, mode in RECONSTRUCTIONS:
            r = [
                x for x in rows if x["preset"] == preset and x["method"] == method and x["completion"] == mode
            ]
            ok = [x for x in r if "error" not in x]
            if not r:
                continue
            row = {
                "preset": preset,
                "method": method,
                "completion": mode,
                "parts": len(ok),
                "failed": len(r) - len(ok),
            }
            for k in RECON_METRICS:
                vals = [x[k] for x in ok if x.get(k) is not None]
                row[k] = round(float(np.mean(vals)), 4) if vals else None
            used = [x["completion_used"] for x in ok if x.get("completion_used") is not None]
            row["completion used"] = f"{sum(used)}/{len(used)}" if used else "–"
            stages = sorted({s for x in ok for s in x["timings"]} - {"total"})
            means = {s: float(np.mean([x["timings"].get(s, 0.0) for x in ok])) for s in stages}
            row["seconds"] = round(float(np.mean([x["seconds"] for x in ok])), 1) if ok else None
            # stages under 0.05 s (validate, normalise, ...) are left out of the cell
            row["s per stage"] = ", ".join(f"{s} {v:.2f}" for s, v in means.items() if v >= 0.05)
            comp = [x["completion_seconds"] for x in ok if x.get("completion_seconds") is not None]
            row["s completion"] = round(float(np.mean(comp)), 2) if comp else None
            out.append(row)
    return out


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def md_table(rows: list[dict]) -> str:
    if not rows:
        return "_no rows_"
    cols = list(rows[0])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def markdown(result: dict) -> str:
    parts = [
        f"Machine: {machine_line(result['machine'])}; load average {result['load_average']}; "
        f"commit {result['commit']}; {result['config']['parts']} test parts.",
        "",
        "Completion per preset:",
        "",
        md_table(result["completion_per_preset"]),
        "",
        "Estimates behind completion=auto:",
        "",
        md_table(result["completion_estimates"]),
        "",
        "Outlier filter against the scanner's ground truth:",
        "",
        md_table(result["outlier_filter"]),
        "",
        "Fixed vs adaptive density:",
        "",
        md_table(result["density"]),
    ]
    if result.get("reconstruction_per_preset"):
        parts += ["", "Reconstruction per preset:", "", md_table(result["reconstruction_per_preset"])]
    return "\n".join(parts)


def plots(result: dict, figures: Path, stem: str) -> list[Path]:
    """CD-L1 per preset: partial, unfiltered, fixed, adaptive completion."""
    plt = pyplot()
    rows = result["completion_per_preset"]
    keys = ("partial", *VARIANTS)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    w = 0.8 / len(keys)
    for i, k in enumerate(keys):
        ax.bar(np.arange(len(rows)) + i * w, [r[f"cd_l1 {k}"] for r in rows], w, label=k)
    ax.set_xticks(np.arange(len(rows)) + w * (len(keys) - 1) / 2, [r["preset"] for r in rows])
    ax.set_ylabel("CD-L1 to the complete part (unit sphere)")
    ax.legend()
    fig.tight_layout()
    figures.mkdir(parents=True, exist_ok=True)
    path = figures / f"{stem}_presets.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", type=Path, default=DEFAULT_CHECKPOINT_DIR)
    ap.add_argument("--shards", type=Path, default=Path("data/test"))
    ap.add_argument("--limit", type=int, default=None, help="test parts (default 32; 4 in a quick run)")
    ap.add_argument("--pairs-per-preset", type=int, default=1, help="scans per part and preset")
    ap.add_argument("--reconstruct", type=int, default=0, help="test parts for the reconstruction comparison")
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--out", type=Path, default=RESULTS / "completion.json")
    ap.add_argument("--figures", type=Path, default=FIGURES)
    ap.add_argument("--quick", action="store_true", help="tag the result as a quick run")
    a = ap.parse_args(argv)
    # a run redirected into bench/results/quick/ by ``python -m bench completion --quick`` is one
    a.quick = a.quick or a.out.parent.name == "quick"
    import torch

    torch.set_num_threads(1)  # the machine is shared; rows of one run stay comparable
    # ``python -m bench completion --quick`` passes no --limit: a quick run is 4 parts
    limit = a.limit if a.limit is not None else (4 if a.quick else 32)
    shards = sorted(a.shards.glob("*.npz"))[:limit]
    if not shards:
        raise SystemExit(f"no test shards in {a.shards}: python -m models.data.generate --split test")
    result = {
        **stamp(),
        "command": " ".join(["python -m bench.completion", *(sys.argv[1:] if argv is None else argv)]),
    }
    t0 = time.perf_counter()
    rows = completion_rows(a.weights, shards, a.pairs_per_preset)
    recon = reconstruction_rows(shards[: a.reconstruct], a.resolution) if a.reconstruct else []
    result.update(
        convention="completion: the partial scan's unit sphere, 8192 complete-surface samples; "
        "reconstruction: unit cube of the reference, F-score at 1 %",
        baseline="the partial scan itself (completion); c2r3d-nocomplete on the partial scan and screened "
        "Poisson (reconstruction); same inputs, same run",
        config={
            "parts": len(shards),
            "scans_per_preset": a.pairs_per_preset,
            "reconstruct_parts": a.reconstruct,
            "resolution": a.resolution,
            "auto_coverage": DEFAULT_OPTIONS.auto_coverage,
            "auto_noise": DEFAULT_OPTIONS.auto_noise,
            "outlier_factor": DEFAULT_OPTIONS.outlier_factor,
            "adaptive_range": f"{ADAPTIVE_OPTIONS.min_output}-{ADAPTIVE_OPTIONS.max_output}",
            "load_average_after": str(stamp()["load_average"]),
            "wall_seconds": round(time.perf_counter() - t0, 1),
        },
        **split_completion(summarise_completion(rows)),
        density=summarise_density(rows),
        reconstruction_per_preset=summarise_reconstruction(recon),
        details={"completion": rows, "reconstruction": recon},
    )
    return publish(result, a, plots, markdown)


if __name__ == "__main__":
    main()
