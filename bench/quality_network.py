r"""The occupancy network, its three ablations and the two-stage method against screened Poisson
and ball pivoting on the fixed synthetic test split, same inputs, same run.

    LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2 MALLOC_CONF=dirty_decay_ms:-1,muzzy_decay_ms:-1 \\
    python -m bench.quality_network --test-dir data/test --out bench/results/quality_network.json

Input per part: the first ``--preset`` scan (a partial virtual tripod scan, floor returns
removed, outliers kept) of each shard of ``--test-dir`` (``python -m models.data.generate
--split test``), normalised into the unit sphere exactly as the pipeline does. Each method gets
the same cloud; Poisson gets PCA normals oriented towards the scanner positions (their cost is
counted in its seconds), and so does ball pivoting. The learned methods get the cloud without
normals, so their fields are never anchored to the scan (``models.nets.anchor``): this bench
measures the networks themselves (the paper's Table 6). ``ablation-<flag>`` loads its weights from
``<checkpoint-dir>/ablations/<flag>/``; ``c2r3d`` is the two-stage method (completion on, then
the occupancy network) with the shipped weights. ``--methods`` picks a subset. Meshes go back to millimetres and are compared with the part's
ground-truth mesh by ``models.metrics.compare_meshes`` in the unit-cube convention (Occupancy
Networks: lengths divided by the reference's largest bounding-box edge): Chamfer-L1, F-score at
tau = 1 %, normal consistency, volumetric IoU; plus the watertight share and seconds per part.
Writes per-part rows, per-family and overall means to ``--out`` and prints a Markdown table.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from models.data.dataset import load_part
from models.methods import TwoStageOptions, no_progress
from models.metrics import compare_meshes, mesh_quality
from models.nets.occupancy_method import clear_network_cache, get_networks, reconstruct_network
from models.preprocess import estimate_normals, normalize_unit_sphere
from models.registry import METHODS as REGISTRY
from models.structures import Mesh, PointCloud
from models.train.export import cpu_model

KEYS = ("chamfer_l1", "fscore@0.01", "normal_consistency", "iou")


def test_input(ps, preset: str) -> PointCloud:
    scan = ps.scans[preset][0]
    keep = ~np.asarray(scan.is_floor, bool)
    return PointCloud(
        points=np.asarray(scan.points, np.float32)[keep],
        units="mm",
        scanner_positions=np.asarray(scan.scanner_positions, np.float32),
        scan_index=np.asarray(scan.scan_index, np.int32)[keep],
    )


def run_network(cloud: PointCloud, params: TwoStageOptions, checkpoint_dir: Path) -> Mesh:
    return reconstruct_network(cloud, params, no_progress, checkpoint_dir=checkpoint_dir).mesh


def _ablation(flag: str) -> Callable[[PointCloud, TwoStageOptions, Path], Mesh]:
    def run(cloud: PointCloud, params: TwoStageOptions, checkpoint_dir: Path) -> Mesh:
        return reconstruct_network(
            cloud, params, no_progress, checkpoint_dir=checkpoint_dir / "ablations" / flag
        ).mesh

    return run


def run_two_stage(cloud: PointCloud, params: TwoStageOptions, checkpoint_dir: Path) -> Mesh:

    return REGISTRY["c2r3d"].run(cloud, replace(params, completion="on"), no_progress).mesh


def _baseline(name: str) -> Callable[[PointCloud, TwoStageOptions, Path], Mesh]:
    def run(cloud: PointCloud, params: TwoStageOptions, checkpoint_dir: Path) -> Mesh:
        return REGISTRY[name].run(estimate_normals(cloud), params, no_progress).mesh

    return run


METHODS: dict[str, Callable[[PointCloud, TwoStageOptions, Path], Mesh]] = {
    "c2r3d-nocomplete": run_network,
    **{f"ablation-{flag}": _ablation(flag) for flag in ("no_dc", "no_lsa", "no_ba")},
    "c2r3d": run_two_stage,
    "poisson": _baseline("poisson"),
    "ball-pivoting": _baseline("ball-pivoting"),
}


def evaluate(
    test_dir: Path,
    checkpoint_dir: Path,
    preset: str = "tripod-2-views",
    resolution: int = 128,
    limit: int = 0,
    n_samples: int = 50_000,
    methods: tuple[str, ...] = tuple(METHODS),
) -> dict:
    unknown = set(methods) - set(METHODS)
    if unknown:
        raise ValueError(f"unknown method(s) {sorted(unknown)}; choose from {list(METHODS)}")
    shards = sorted(test_dir.glob("*.npz"))
    if limit:
        shards = shards[:limit]
    params = TwoStageOptions(resolution=resolution, seed=0)
    rows = []
    clear_network_cache()
    # load (and hash-check) the weights outside the timings
    get_networks("cpu", checkpoint_dir)
    for path in shards:
        ps = load_part(path)
        gt = Mesh(np.asarray(ps.mesh_vertices, np.float64), np.asarray(ps.mesh_faces, np.int64), units="mm")
        cloud, transform = normalize_unit_sphere(test_input(ps, preset))
        for name in methods:
            fn = METHODS[name]
            row = {"part": path.stem, "family": ps.family, "method": name, "input_points": len(cloud)}
            t0 = time.perf_counter()
            try:
                mesh = fn(cloud, params, checkpoint_dir)
                row["seconds"] = time.perf_counter() - t0
                mesh_mm = transform.inverse_mesh(mesh, "mm")
                m = compare_meshes(
                    mesh_mm, gt, n_samples=n_samples, normalise="unit_cube", iou_points=n_samples
                )
                row.update({k: m.get(k) for k in KEYS})
                row["watertight"] = bool(mesh_quality(mesh_mm)["watertight"])
            except Exception as e:
                row.update({"seconds": time.perf_counter() - t0, "error": f"{type(e).__name__}: {e}"[:300]})
            rows.append(row)
            print(json.dumps(row), flush=True)
    return {"rows": rows, "summary": summarise(rows)}


def _mean(vals: list) -> float | None:
    v = [x for x in vals if x is not None]
    return float(np.mean(v)) if v else None


def summarise(rows: list[dict]) -> dict:
    out: dict = {}
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        fams = sorted({r["family"] for r in mine})
        entry = {
            "parts": len(mine),
            "failed": sum("error" in r for r in mine),
            "mean": {k: _mean([r.get(k) for r in mine]) for k in KEYS},
            "watertight_share": _mean([float(r.get("watertight", False)) for r in mine]),
            "seconds_per_part": _mean([r["seconds"] for r in mine]),
            "per_family": {
                f: {k: _mean([r.get(k) for r in mine if r["family"] == f]) for k in KEYS} for f in fams
            },
        }
        out[method] = entry
    return out


def markdown(summary: dict) -> str:
    lines = [
        "| method | parts (failed) | CD-L1 | F@1% | NC | IoU | watertight | s/part |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def f(x, fmt):
        return "n/a" if x is None else format(x, fmt)

    for name, e in summary.items():
        m = e["mean"]
        lines.append(
            f"| {name} | {e['parts']} ({e['failed']}) | {f(m['chamfer_l1'], '.4f')} | {f(m['fscore@0.01'], '.3f')} | "
            f"{f(m['normal_consistency'], '.3f')} | {f(m['iou'], '.3f')} | {f(e['watertight_share'], '.2f')} | "
            f"{f(e['seconds_per_part'], '.1f')} |"
        )
    return "\n".join(lines)


def family_table(summary: dict, key: str = "iou") -> str:
    """Markdown: one row per family, one column per method, the mean ``key`` (n/a when absent)."""
    methods = list(summary)
    families = sorted({f for e in summary.values() for f in e["per_family"]})
    lines = ["| family | " + " | ".join(methods) + " |", "|---" * (len(methods) + 1) + "|"]
    for fam in families:
        cells = []
        for m in methods:
            v = summary[m]["per_family"].get(fam, {}).get(key)
            cells.append("n/a" if v is None else f"{v:.2f}")
        lines.append(f"| {fam} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(
    test_dir: Path = Path("data/test"),
    checkpoint_dir: Path = Path("models/weights"),
    out: Path = Path("bench/results/quality_network.json"),
    preset: str = "tripod-2-views",
    resolution: int = 128,
    limit: int = 0,
    n_samples: int = 50_000,
    threads: int = 2,
    methods: str = ",".join(METHODS),
) -> None:
    torch.set_num_threads(threads)
    t0 = time.time()
    chosen = tuple(m.strip() for m in methods.split(",") if m.strip())
    res = evaluate(test_dir, checkpoint_dir, preset, resolution, limit, n_samples, chosen)
    res["machine"] = f"{cpu_model()}, {threads} torch threads"
    res["wall_s"] = time.time() - t0
    res["settings"] = {
        "preset": preset,
        "resolution": resolution,
        "n_samples": n_samples,
        "normalise": "unit_cube",
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(markdown(res["summary"]))
    print()
    print(family_table(res["summary"]))


if __name__ == "__main__":
    import typer

    typer.run(main)
