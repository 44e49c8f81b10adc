"""Refinement variants on the same reconstructions: which post-processing of a learned mesh
(snapping onto the scan, unseen enclosed shells dropped, Taubin passes before or after) scores best.

    python -m bench.refine_variants --split val            # choose on the validation split
    python -m bench.refine_variants --quick                # 2 val parts x 1 preset, 64^3, minutes
    python -m bench.refine_variants --split test --parts 0,3 --presets noisy

Each input is reconstructed ONCE by the method (``c2r3d`` unless ``--method``; its default
test-time views; ``refine`` off); every variant then post-processes that same mesh in the scan's
frame with ``models.pipeline.refine_observed`` (its ``RefineConfig``, the one function the
pipeline calls; frame-independent, see there) and is scored with ``models.pipeline
.reference_metrics`` against the part's CAD mesh (unit-cube convention, F-score at 1 %) and
``mesh_quality`` (watertight). So the variants differ only in the post-processing, and the
reconstruction's seconds are paid once. Screened Poisson runs on the same inputs in the same run
as the baseline row.

Inputs are the quality bench's (``bench.quality.synthetic_cases``): each part's first scan with
each chosen preset, floor returns removed, outliers kept, millimetres. The default split is
``val`` (seeds from 2,000,000), so a variant is chosen without looking at the test split; the
product's default is then measured on the test split by ``bench.quality``. Rows are cached like
the quality bench's (``bench/results/cache/refine_variants``, keyed by the code fingerprint), so a
killed run resumes and ``--shard i/n`` splits the work over processes.
Writes ``bench/results/refine_variants.json`` and prints the tables.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench.env import FIGURES, RESULTS, publish, resolve_device, stamp
from bench.quality import (
    METRIC_KEYS,
    Case,
    QualityConfig,
    RowCache,
    _csv,
    group_table,
    parse_shard,
    run_case,
    summarise,
    synthetic_cases,
)
from models.errors import C2R3DError, WeightsUnavailable
from models.postprocess.refine import RefineConfig
from models.structures import Mesh

OUT = RESULTS / "refine_variants.json"
ROW_CACHE = RESULTS / "cache" / "refine_variants"
COLUMNS = ("cd_l1", "f@1%", "nc", "iou", "watertight", "components", "seconds")


def _refine(config: RefineConfig) -> Callable:
    def run(mesh: Mesh, cloud, options) -> Mesh:
        from models.pipeline import refine_observed

        return refine_observed(mesh, cloud, replace(options, refine_config=config))[0]

    return run


def _then_smooth(first: Callable, iterations: int) -> Callable:
    def run(mesh: Mesh, cloud, options) -> Mesh:
        from models.postprocess.smooth import SmoothConfig, taubin_smooth

        return taubin_smooth(first(mesh, cloud, options), SmoothConfig(iterations=iterations))[0]

    return run


#: name -> post-processing of the method's unrefined mesh (scan frame, cleaned cloud, options)
VARIANTS: dict[str, Callable | None] = {
    "off": None,
    "observed": _refine(RefineConfig(drop_unseen_enclosed=False, smooth_iterations=0)),
    "observed+drop": _refine(RefineConfig(drop_unseen_enclosed=True, smooth_iterations=0)),
    "smooth5+observed+drop": _refine(RefineConfig(drop_unseen_enclosed=True, smooth_iterations=5)),
    "smooth10+observed+drop": _refine(RefineConfig(drop_unseen_enclosed=True, smooth_iterations=10)),
    "smooth20+observed+drop": _refine(RefineConfig(drop_unseen_enclosed=True, smooth_iterations=20)),
    "observed+drop+smooth5": _then_smooth(
        _refine(RefineConfig(drop_unseen_enclosed=True, smooth_iterations=0)), 5
    ),
    "smooth10+observed+drop+smooth5": _then_smooth(
        _refine(RefineConfig(drop_unseen_enclosed=True, smooth_iterations=10)), 5
    ),
}

QUICK = QualityConfig(
    parts=(0, 9), presets=("tripod-2-views",), resolution=64, metric_points=10_000, split="val", samples=False
)
FULL = QualityConfig(
    parts=(0, 3, 6, 9, 12, 15),
    presets=("tripod-2-views", "single-view", "noisy"),
    split="val",
    samples=False,
)


def _score(mesh: Mesh, case: Case, options) -> dict:
    from models.metrics import mesh_quality
    from models.pipeline import reference_metrics

    m = reference_metrics(mesh, case.reference, np.zeros(3), case.cloud.units, options)
    row = {
        key: (None if m.get(s, {}).get(n) is None else float(m[s][n])) for key, (s, n) in METRIC_KEYS.items()
    }
    quality = mesh_quality(mesh)
    row["watertight"] = bool(quality["watertight"])
    row["components"] = int(quality["components"])
    return row


def variant_rows(case: Case, method: str, config: QualityConfig) -> list[dict]:
    """One reconstruction of ``case`` by ``method`` (refine off, anchor ``config.anchor[0]``),
    then a row per variant.
    """
    from models.pipeline import ReconstructOptions, subsample
    from models.preprocess import clean
    from models.reconstruct import reconstruct

    base = {"case": case.name, "group": case.group, "family": case.family, "points": len(case.cloud)}
    options = ReconstructOptions(
        method=method,
        resolution=config.resolution,
        metric_points=config.metric_points,
        device=config.device,
        max_points=config.max_points,
        refine="off",
        anchor=config.anchor[0],
    )
    t0 = time.perf_counter()
    try:
        result = reconstruct(case.cloud, options)
    except (WeightsUnavailable, C2R3DError) as exc:
        status = "weights unavailable" if isinstance(exc, WeightsUnavailable) else f"failed: {exc.code}"
        return [{**base, "method": name, "status": status, "detail": str(exc)[:200]} for name in VARIANTS]
    seconds = time.perf_counter() - t0
    # the cloud the pipeline refines (its subsample and clean stages), here in the scan's frame
    cleaned, _ = clean(subsample(case.cloud, options), options.clean)
    rows = []
    for name, post in VARIANTS.items():
        p0 = time.perf_counter()
        mesh = result.mesh if post is None else post(result.mesh, cleaned, options)
        post_seconds = time.perf_counter() - p0
        rows.append(
            {
                **base,
                "method": name,
                "status": "ok",
                "reconstruct_seconds": seconds,
                "post_seconds": post_seconds,
                "seconds": seconds + post_seconds,
                **_score(mesh, case, options),
            }
        )
    return rows


def evaluate(config: QualityConfig, method: str, cache: RowCache, shard=(0, 1), progress=print) -> dict:
    t0 = time.perf_counter()
    run_stamp = stamp()
    cases = synthetic_cases(config)[shard[0] :: shard[1]]
    rows, reused = [], 0
    for case in cases:
        key = f"{method}|anchor:{config.anchor[0]}|variants:{','.join(VARIANTS)}"
        cached = cache.get(case, key)
        if cached is None:
            cached = {"rows": variant_rows(case, method, config)}
            cache.put(case, key, cached)
        else:
            reused += 1
        baseline = cache.get(case, "poisson")
        if baseline is None:
            baseline = run_case(case, "poisson", config)
            cache.put(case, "poisson", baseline)
        rows += cached["rows"] + [baseline]
        for r in rows[-len(VARIANTS) - 1 :]:
            r["scope"] = "all"
        progress(
            f"{case.group:<16} {case.name:<20} "
            + " ".join(f"{r['method']}={r.get('f@1%') or 0:.3f}" for r in cached["rows"])
        )
    means = summarise(rows, "scope")  # one group: every input
    return {
        "bench": "refine_variants",
        **run_stamp,
        "load_average_after": stamp()["load_average"],
        "wall_seconds": time.perf_counter() - t0,
        "reused_inputs": reused,
        "config": {
            "method": method,
            "split": config.split,
            "parts": list(config.parts) if config.parts is not None else "all",
            "presets": list(config.presets),
            "resolution": config.resolution,
            "metric_points": config.metric_points,
            "device": config.device,
            "anchor": config.anchor[0],
            "variants": list(VARIANTS),
        },
        "convention": "unit cube of the reference (lengths / its longest bbox side), F-score at 1 %",
        "baseline": "screened Poisson (poisson) on the same inputs, same run",
        "rows": rows,
        "mean": means.get("all", {}),
        "by_group": summarise(rows, "group"),
    }


def markdown(result: dict) -> str:
    parts = [f"**all inputs ({result['config']['split']} split)**\n\n" + group_table(result["mean"], COLUMNS)]
    for group, entries in result["by_group"].items():
        parts.append(f"**{group}**\n\n" + group_table(entries, COLUMNS))
    return "\n\n".join(parts)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--split", choices=("val", "test"))
    parser.add_argument("--parts", help="comma-separated part indices of the split")
    parser.add_argument("--presets", help="comma-separated scanner presets")
    parser.add_argument("--method", default="c2r3d", help="the learned method whose mesh is post-processed")
    parser.add_argument("--resolution", type=int)
    parser.add_argument(
        "--anchor", choices=("auto", "on", "off"), help="the method's anchor mode (default auto)"
    )
    parser.add_argument("--device", default="auto")
    parser.add_argument("--shard", help="i/n: every n-th input from the i-th, into the cache only")
    parser.add_argument("--cache", type=Path, default=ROW_CACHE)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--figures", type=Path, default=FIGURES)
    args = parser.parse_args(argv)
    config = QUICK if args.quick else FULL
    overrides = {
        "split": args.split,
        "parts": _csv(args.parts, int),
        "presets": _csv(args.presets),
        "resolution": args.resolution,
        "anchor": (args.anchor,) if args.anchor else None,
        "device": resolve_device(args.device),
    }
    config = replace(config, **{k: v for k, v in overrides.items() if v is not None})
    shard = parse_shard(parser, args.shard)
    name = "rows" if shard == (0, 1) else f"shard-{shard[0]}-of-{shard[1]}"
    result = evaluate(config, args.method, RowCache(args.cache, config, name), shard)
    if shard != (0, 1):
        print(
            f"shard {args.shard}: {len(result['rows'])} rows in {args.cache} (run without --shard to publish)"
        )
        return result
    return publish(result, args, lambda *a: [], markdown)


if __name__ == "__main__":
    main()
