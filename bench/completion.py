"""Stage 1 measured: completion Chamfer per scanner preset on the test split, and (when the
occupancy weights exist) two-stage vs one-stage reconstruction on a few test parts.

    python -m models.completion.data --shards data/test --out data/completion/test.npz \\
        --presets single-view,tripod-2-views,noisy,tripod-4-views,clean
    python -m bench.completion [--weights models/weights] [--pairs-per-preset 64] [--reconstruct 4]

Completion: every pair of the test cache (partial and complete surface both in the PARTIAL's
unit-sphere frame, as at inference) is completed with the shipped weights; Chamfer distances to
8192 complete-surface samples are reported for (a) the partial input itself, (b) the raw network
output (2048 points) and (c) the merged completed cloud (observed + inferred, <= 3000), with
CD-L1 = 0.5 (mean d(a->b) + mean d(b->a)) and CD-L2 = mean d^2 + mean d^2 (x 10^4, as FMPNet and
PCN report it; their clouds are normalised differently, so the numbers are not comparable to
FMPNet's 15.96 on 3D-EPN). The coverage estimate is set against the true coverage (share of the
complete surface within TRUE_COVERAGE_TAU = 0.05 of the 2048-point partial, unit-sphere units) to choose ``auto_coverage``.

Reconstruction: for ``--reconstruct N`` test parts and each training preset, ``c2r3d``
(completion on), ``c2r3d-nocomplete`` and ``poisson`` through ``models.pipeline.reconstruct``
against the ground-truth mesh (CD-L1, F-score@1%, NC, IoU, seconds per stage).

Writes ``bench/results/completion.json`` and prints the markdown tables of docs/completion.md.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bench.env import machine_line, stamp, write_json
from models.checkpoints import DEFAULT_CHECKPOINT_DIR
from models.completion.complete import CompletionOptions, chamfer, complete, surface_coverage
from models.completion.data import load_cache
from models.nets.completion import load_completion

#: unit-sphere distance within which a complete-surface sample counts as seen (about the spacing
#: of a 2048-point FPS partial)
TRUE_COVERAGE_TAU = 0.05
PRESETS = ("single-view", "tripod-2-views", "noisy", "tripod-4-views", "clean")


def completion_rows(weights: Path, cache: Path, per_preset: int, options: CompletionOptions) -> list[dict]:
    import torch

    torch.set_num_threads(2)
    model, record = load_completion(weights)
    pairs = load_cache(cache)
    rows = []
    for preset in PRESETS:
        idx = np.flatnonzero(pairs.preset == preset)[:per_preset]
        for i in idx:
            gt, _ = pairs.target(int(i))
            part = pairs.partial[int(i)]
            t0 = time.perf_counter()
            out = complete(model, part, options, seed=0)
            sec = time.perf_counter() - t0
            rows.append(
                {
                    "preset": preset,
                    "family": str(pairs.family[pairs.part[i]]),
                    "partial": chamfer(part, gt),
                    "network": chamfer(out.predicted, gt),
                    "completed": chamfer(out.points, gt),
                    "coverage_estimate": out.coverage,
                    "true_coverage": surface_coverage(gt, part, TRUE_COVERAGE_TAU),
                    "inferred_points": out.n_inferred,
                    "seconds": sec,
                }
            )
    return rows


def summarise(rows: list[dict]) -> list[dict]:
    out = []
    for preset in PRESETS:
        r = [x for x in rows if x["preset"] == preset]
        if not r:
            continue

        def mean(key, metric, r=r):
            return float(np.mean([x[key][metric] for x in r]))

        out.append(
            {
                "preset": preset,
                "pairs": len(r),
                **{f"{k}_cd_l1": mean(k, "cd_l1") for k in ("partial", "network", "completed")},
                **{f"{k}_cd_l2e4": 1e4 * mean(k, "cd_l2") for k in ("partial", "network", "completed")},
                "completed_better_share": float(
                    np.mean([x["completed"]["cd_l1"] < x["partial"]["cd_l1"] for x in r])
                ),
                "coverage_estimate": float(np.mean([x["coverage_estimate"] for x in r])),
                "true_coverage": float(np.mean([x["true_coverage"] for x in r])),
                "inferred_points": float(np.mean([x["inferred_points"] for x in r])),
                "seconds": float(np.mean([x["seconds"] for x in r])),
            }
        )
    return out


def reconstruction_rows(n_parts: int, presets: tuple[str, ...], resolution: int) -> list[dict]:
    from models.data.dataset import load_part
    from models.metrics.compare import tau_key
    from models.pipeline import ReconstructOptions, reconstruct
    from models.structures import Mesh

    rows = []
    shards = sorted(Path("data/test").glob("*.npz"))[:n_parts]
    for shard in shards:
        part = load_part(shard)
        ref = Mesh(vertices=part.mesh_vertices, faces=part.mesh_faces.astype(np.int64), units="mm")
        for preset in presets:
            scan = part.scans[preset][0]
            cloud = scan.to_cloud().select(~scan.is_floor)
            for method, completion in (
                ("c2r3d", "on"),
                ("c2r3d", "auto"),
                ("c2r3d-nocomplete", "off"),
                ("poisson", "off"),
            ):
                opts = ReconstructOptions(
                    method=method,
                    completion=completion,
                    resolution=resolution,
                    reference=ref,
                    metric_points=20_000,
                )
                t0 = time.perf_counter()
                try:
                    res = reconstruct(cloud, opts)
                except Exception as e:  # a failure is a result here, recorded with its type
                    rows.append(
                        {
                            "part": shard.name,
                            "preset": preset,
                            "method": method,
                            "completion": completion,
                            "error": f"{type(e).__name__}: {e}",
                        }
                    )
                    continue
                m = res.metrics
                ref_m = m.get("reference", m)
                rows.append(
                    {
                        "part": shard.name,
                        "preset": preset,
                        "method": method,
                        "completion": completion,
                        "seconds": time.perf_counter() - t0,
                        "timings": res.timings,
                        "metrics": {
                            k: ref_m.get(k)
                            for k in ("chamfer_l1", "normal_consistency", "iou", tau_key("fscore", 0.01))
                            if k in ref_m
                        },
                        "completion_info": m.get("completion"),
                        "provenance": m.get("provenance"),
                    }
                )
    return rows


def markdown(summary: list[dict], meta: dict) -> str:
    lines = [
        f"Machine: {machine_line(meta['machine'])}; load average {meta['load_average']}; commit {meta['commit']}.",
        "",
        "| preset | pairs | CD-L1 partial | CD-L1 network | CD-L1 completed | CD-L2x1e4 partial | CD-L2x1e4 network | CD-L2x1e4 completed | completed better | coverage est. | true coverage | inferred pts | s/cloud |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary:
        lines.append(
            f"| {s['preset']} | {s['pairs']} | {s['partial_cd_l1']:.4f} | {s['network_cd_l1']:.4f} | {s['completed_cd_l1']:.4f} | "
            f"{s['partial_cd_l2e4']:.1f} | {s['network_cd_l2e4']:.1f} | {s['completed_cd_l2e4']:.1f} | "
            f"{100 * s['completed_better_share']:.0f}% | {s['coverage_estimate']:.2f} | {s['true_coverage']:.2f} | "
            f"{s['inferred_points']:.0f} | {s['seconds']:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", type=Path, default=DEFAULT_CHECKPOINT_DIR)
    ap.add_argument("--cache", type=Path, default=Path("data/completion/test.npz"))
    ap.add_argument("--pairs-per-preset", type=int, default=64)
    ap.add_argument("--reconstruct", type=int, default=0, help="test parts for the reconstruction comparison")
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--out", type=Path, default=Path("bench/results/completion.json"))
    a = ap.parse_args()
    meta = stamp()
    rows = completion_rows(a.weights, a.cache, a.pairs_per_preset, CompletionOptions())
    summary = summarise(rows)
    payload = {**meta, "command": "python -m bench.completion", "summary": summary, "rows": rows}
    if a.reconstruct:
        payload["reconstruction"] = reconstruction_rows(
            a.reconstruct, ("single-view", "tripod-2-views"), a.resolution
        )
    write_json(a.out, payload)
    print(markdown(summary, meta))
    for r in payload.get("reconstruction", []):
        print(r)


if __name__ == "__main__":
    main()
