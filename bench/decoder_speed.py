"""Occupancy decoding on the CPU: queries per second and mesh metrics per inference setting.

    python -m bench.decoder_speed                       # 4 test parts, tripod-2-views, 128^3
    python -m bench.decoder_speed --parts 0,9 --resolution 64

Each test part's scan is cleaned and normalised as the pipeline does, then meshed by
``c2r3d-nocomplete`` (``models.nets.occupancy_method.reconstruct_network``) once per setting of
``InferenceConfig``: the old single pass of 65 536 queries, cache-sized decoder passes, the
same with bfloat16 autocast (all with one view), and 2 and 4 test-time views (the queries
counted are those of every view). Every setting sees the same input, weights and grid, so the mesh
differences (IoU, F@1 %, Chamfer-L1 against the part, and Chamfer-L1 to the float32 mesh)
measure what the setting changes, and the seconds compare within one run. Writes
``bench/results/decoder_speed.json`` and prints a markdown table.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from bench.env import RESULTS, machine_line, stamp, write_json

OUT = RESULTS / "decoder_speed.json"

#: name -> InferenceConfig keyword arguments; the first is the reference the others are compared with
SETTINGS: dict[str, dict] = {
    "fp32, one pass of 65536": {"decode_chunk": 65_536, "views": 1},
    "fp32, passes of 4096": {"decode_chunk": 4096, "views": 1},
    "fp32, passes of 1024": {"decode_chunk": 1024, "views": 1},
    "fp32, passes of 256": {"decode_chunk": 256, "views": 1},
    "bf16, passes of 1024": {"decode_chunk": 1024, "half_precision_on_cpu": True, "views": 1},
    "fp32, passes of 1024, 2 views": {"decode_chunk": 1024, "views": 2},
    "fp32, passes of 1024, 4 views": {"decode_chunk": 1024, "views": 4},
}


def run(parts: tuple[int, ...], preset: str, resolution: int, metric_points: int) -> dict:
    from bench.quality import QualityConfig, synthetic_cases
    from models.methods import NetworkOptions
    from models.metrics import compare_meshes
    from models.nets.occupancy_method import InferenceConfig, reconstruct_network
    from models.preprocess import clean, normalize_unit_sphere

    cases = synthetic_cases(QualityConfig(parts=parts, presets=(preset,), samples=False))
    rows = []
    for case in cases:
        cleaned, _ = clean(case.cloud)
        unit, transform = normalize_unit_sphere(cleaned)
        # the network's own field: anchoring would skip the queries near the scan
        params = NetworkOptions(resolution=resolution, seed=0, anchor="off")
        reference_mesh = None
        for name, kwargs in SETTINGS.items():
            t0 = time.perf_counter()
            result = reconstruct_network(unit, params, inference=InferenceConfig(**kwargs))
            seconds = time.perf_counter() - t0
            queries = result.report["inference"]["queries"]
            mesh = transform.inverse_mesh(result.mesh, case.cloud.units)
            m = compare_meshes(mesh, case.reference, n_samples=metric_points, iou_points=metric_points)
            row = {
                "case": case.name,
                "setting": name,
                **kwargs,
                "seconds": seconds,
                "queries": queries,
                "queries_per_s": queries / seconds,
                "iou": m["iou"],
                "f@1%": m["fscore@0.01"],
                "cd_l1": m["chamfer_l1"],
            }
            if reference_mesh is None:
                reference_mesh = mesh
                row["cd_l1_to_first"] = 0.0
            else:
                row["cd_l1_to_first"] = compare_meshes(
                    mesh, reference_mesh, n_samples=metric_points, iou_points=0
                )["chamfer_l1"]
            rows.append(row)
            print(
                f"{case.name:<16} {name:<26} {seconds:6.1f} s {row['queries']:>8} q "
                f"{row['queries_per_s']:8.0f} q/s IoU {row['iou']:.3f} F@1% {row['f@1%']:.3f} "
                f"d {row['cd_l1_to_first']:.2e}",
                flush=True,
            )
    summary = {}
    for name in SETTINGS:
        rs = [r for r in rows if r["setting"] == name]
        summary[name] = {
            k: float(np.mean([r[k] for r in rs]))
            for k in ("seconds", "queries_per_s", "iou", "f@1%", "cd_l1", "cd_l1_to_first")
        }
        summary[name]["total_seconds"] = float(sum(r["seconds"] for r in rs))
    first = next(iter(SETTINGS))
    for name in SETTINGS:
        summary[name]["speedup"] = summary[first]["total_seconds"] / summary[name]["total_seconds"]
    return {
        "bench": "decoder_speed",
        **stamp(),
        "config": {
            "parts": list(parts),
            "preset": preset,
            "resolution": resolution,
            "metric_points": metric_points,
            "defaults": asdict(InferenceConfig()),
        },
        "convention": "metrics in the unit cube of the reference part (ONet); cd_l1_to_first: "
        "Chamfer-L1 between this setting's mesh and the first setting's, same convention",
        "rows": rows,
        "summary": summary,
    }


def markdown(result: dict) -> str:
    lines = [
        f"Decoding settings, `c2r3d-nocomplete`, {len(result['config']['parts'])} test parts "
        f"({result['config']['preset']}), {result['config']['resolution']}^3 coarse-to-fine; "
        f"{machine_line(result['machine'])}, commit {result['commit']}.",
        "",
        "| setting | s / part | speed-up | queries / s | IoU | F@1% | CD-L1 | CD-L1 to fp32 one pass |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, s in result["summary"].items():
        lines.append(
            f"| {name} | {s['seconds']:.1f} | {s['speedup']:.2f}x | {s['queries_per_s']:.0f} | "
            f"{s['iou']:.3f} | {s['f@1%']:.3f} | {s['cd_l1']:.4f} | {s['cd_l1_to_first']:.1e} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default="0,3,9,11", help="comma-separated test-split indices")
    parser.add_argument("--preset", default="tripod-2-views")
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--metric-points", type=int, default=50_000)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    parts = tuple(int(x) for x in args.parts.split(","))
    result = run(parts, args.preset, args.resolution, args.metric_points)
    write_json(args.out, result)
    print(markdown(result))
    return result


if __name__ == "__main__":
    main()
