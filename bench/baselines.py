"""The classical baselines side by side, through the same pipeline, on the same inputs.

    python -m bench.baselines                  # ~2-4 minutes on 2 cores; writes bench/results/baselines.json
    python -m bench.baselines --parts 2 --presets clean --methods poisson

Inputs: trimesh primitives (sphere, box; 20k area-uniform samples, exact normals dropped so each
method estimates its own), synthetic industrial parts (``models.data.parts``) scanned by the
virtual scanner presets (``models.data.scanner``), and the shipped real sample
``samples/4096_obj_06.pcd`` against its CAD model ``samples/obj_06.stl``. Every run goes through
``models.reconstruct.reconstruct`` with one resolution, so loading, cleaning, normalisation and
metrics are identical; reference metrics follow Occupancy Networks (unit cube of the reference,
F-score at 1 %). The machine and its load are recorded with the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import trimesh

from models.data.parts import make_part
from models.data.scanner import scan_mesh
from models.errors import C2R3DError
from models.io import read_cloud, read_mesh
from models.pipeline import ReconstructOptions
from models.reconstruct import reconstruct
from models.registry import METHODS, OPEN3D_METHODS
from models.structures import Mesh, PointCloud

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "results" / "baselines.json"


def _machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        model = next(
            line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name")
        )
    except (OSError, StopIteration, subprocess.SubprocessError):
        model = platform.processor() or "unknown CPU"
    return f"{model}, {os.cpu_count()} cores"


def _primitive_cases() -> list[tuple[str, PointCloud, Mesh]]:
    cases = []
    for name, mesh in (
        ("sphere r=1", trimesh.creation.icosphere(subdivisions=5)),
        ("box 1.2x0.8x0.5", trimesh.creation.box((1.2, 0.8, 0.5))),
    ):
        points, _ = trimesh.sample.sample_surface(mesh, 20_000, seed=0)
        cases.append(
            (
                f"{name} (20k samples)",
                PointCloud(points=points.astype(np.float32), units="m"),
                Mesh.from_trimesh(mesh),
            )
        )
    return cases


def _part_cases(families: list[str], presets: list[str]) -> list[tuple[str, PointCloud, Mesh]]:
    cases = []
    for family in families:
        part = make_part(family, seed=0)
        reference = Mesh.from_trimesh(part, units="mm")
        for preset in presets:
            cases.append((f"{family} / {preset}", scan_mesh(part, preset, seed=0, units="mm"), reference))
    return cases


def _sample_case() -> list[tuple[str, PointCloud, Mesh]]:
    cloud = read_cloud(ROOT / "samples" / "4096_obj_06.pcd", units="mm")
    reference = read_mesh(ROOT / "samples" / "obj_06.stl", units="mm")
    # the file carries normals; drop them so every method works from points alone, like a scan
    return [("T-LESS obj_06 sample (4096 pts)", replace(cloud, normals=None), reference)]


def run(cases, methods: list[str], resolution: int, metric_points: int) -> list[dict]:
    rows = []
    for case, cloud, reference in cases:
        for method in methods:
            options = ReconstructOptions(
                method=method, resolution=resolution, reference=reference, metric_points=metric_points
            )
            started = time.perf_counter()
            row = {"case": case, "method": method, "points": len(cloud)}
            try:
                result = reconstruct(cloud, options)
            except C2R3DError as exc:
                row.update(error=str(exc), seconds=time.perf_counter() - started)
                rows.append(row)
                print(f"{case:<40} {method:<14} failed: {exc}")
                continue
            m = result.metrics
            row.update(
                seconds=m["timings"]["total"],
                method_seconds=m["timings"]["reconstruct"],
                watertight=m["mesh"]["watertight"],
                components=m["mesh"]["components"],
                faces=m["mesh"]["faces"],
                chamfer_l1=m["reference"]["chamfer_l1"],
                fscore_1pct=m["reference"]["fscore@0.01"],
                iou=m["reference"]["iou"],
                normal_consistency=m["reference"]["normal_consistency"],
                fidelity_share_1pct_diag=m["input_fidelity"]["share_within@1%diag"],
            )
            rows.append(row)
            print(
                f"{case:<40} {method:<14} {row['seconds']:6.2f} s  watertight={row['watertight']!s:<5} "
                f"CD-L1={row['chamfer_l1']:.4f} F@1%={row['fscore_1pct']:.3f} IoU={row['iou']:.3f}"
            )
    return rows


def markdown(rows: list[dict]) -> str:
    lines = [
        "| input | method | points | s (total) | watertight | CD-L1 | F@1% | IoU | NC |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            lines.append(
                f"| {r['case']} | {r['method']} | {r['points']} | {r['seconds']:.2f} | failed: {r['error']} | | | | |"
            )
            continue
        lines.append(
            f"| {r['case']} | {r['method']} | {r['points']} | {r['seconds']:.2f} | {'yes' if r['watertight'] else 'no'} "
            f"| {r['chamfer_l1']:.4f} | {r['fscore_1pct']:.3f} | {r['iou']:.3f} | {r['normal_consistency']:.3f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", default=[name for name in METHODS if name in OPEN3D_METHODS])
    parser.add_argument("--parts", type=int, default=3, help="how many part families (in registry order)")
    parser.add_argument("--presets", nargs="+", default=["clean", "single-view"])
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--metric-points", type=int, default=50_000)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()

    from models.data.parts import FAMILIES

    load_before = os.getloadavg()
    cases = _primitive_cases() + _part_cases(list(FAMILIES)[: args.parts], args.presets) + _sample_case()
    rows = run(cases, args.methods, args.resolution, args.metric_points)
    report = {
        "machine": _machine(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "resolution": args.resolution,
        "metric_points": args.metric_points,
        "convention": "reference metrics in the unit cube of the reference (Occupancy Networks), F-score at tau=0.01",
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(
        f"\nmachine: {report['machine']}, load {load_before[0]:.1f} -> {report['load_average_after'][0]:.1f}\n"
    )
    print(markdown(rows))


if __name__ == "__main__":
    main()
