"""How fast the synthetic data is made on this machine: parts, scans and whole shards per minute.

    python -m bench.data_speed            # ~2-3 minutes; writes bench/results/data_speed.json

Single-process timings (one core) for ``make_part`` per family, ``scan_mesh`` per preset,
surface and occupancy sampling, a whole shard (``make_sample`` + compressed write), and the
throughput of ``generate`` with 2 worker processes. The machine is shared: the load average
before and after is recorded with the numbers, so read them as "on this machine, at this load".
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from models.data.dataset import save_part
from models.data.generate import generate, make_sample
from models.data.parts import FAMILIES, make_part
from models.data.sampling import inside, occupancy_samples, surface_samples, winding_inside
from models.data.scanner import SCANNER_PRESETS, scan_mesh
from models.versions import cpu_model

OUT = Path(__file__).resolve().parent / "results" / "data_speed.json"


def timed(fn, *args, **kwargs) -> tuple[float, object]:
    t0 = time.perf_counter()
    r = fn(*args, **kwargs)
    return time.perf_counter() - t0, r


def main() -> dict:
    load_before = os.getloadavg()
    seeds = range(7_000_000, 7_000_005)
    per_family = {}
    meshes = {}
    for name in FAMILIES:
        times = []
        for s in seeds:
            dt, mesh = timed(make_part, name, s)
            times.append(dt)
        meshes[name] = mesh
        per_family[name] = {"median_ms": 1e3 * statistics.median(times), "faces": int(len(mesh.faces))}
    all_part = [v["median_ms"] for v in per_family.values()]
    parts_per_min = 60_000 / statistics.mean(all_part)

    per_preset = {}
    for preset in SCANNER_PRESETS:
        times, counts = [], []
        for i, mesh in enumerate(meshes.values()):
            dt, cloud = timed(scan_mesh, mesh, preset, 100 + i)
            times.append(dt)
            counts.append(len(cloud) / max(1, len(cloud.scanner_positions)))
        per_preset[preset] = {
            "median_ms": 1e3 * statistics.median(times),
            "max_ms": 1e3 * max(times),
            "scans_per_min": 60 / statistics.mean(times),
            "points_per_view_median": float(np.median(counts)),
            "points_per_view_min": float(np.min(counts)),
            "points_per_view_max": float(np.max(counts)),
        }

    # the two inside tests on the same 100k uniform queries (the labels use the first)
    gear = meshes["gear"]
    q = np.random.default_rng(0).uniform(*gear.bounds, size=(100_000, 3))
    t_contains, lab_contains = timed(inside, gear, q)
    t_winding, lab_winding = timed(winding_inside, gear, q)

    surf_t = [timed(surface_samples, m, 100_000, 0)[0] for m in list(meshes.values())[:6]]
    occ_t = [timed(occupancy_samples, m, 50_000, 50_000, seed=0)[0] for m in list(meshes.values())[:6]]

    with tempfile.TemporaryDirectory() as tmp:
        shard_t, sizes = [], []
        for i in range(4):
            t0 = time.perf_counter()
            sample = make_sample("val", 100 + i)
            path = Path(tmp) / f"s{i}.npz"
            save_part(sample, path)
            shard_t.append(time.perf_counter() - t0)
            sizes.append(path.stat().st_size)
        par_dir = Path(tmp) / "par"
        t0 = time.perf_counter()
        summary = generate("val", 8, par_dir, start=200, workers=2)
        par_s = time.perf_counter() - t0

    result = {
        "machine": {
            "cpu": cpu_model(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "load_average_before": [round(x, 2) for x in load_before],
            "load_average_after": [round(x, 2) for x in os.getloadavg()],
        },
        "parts": {
            "per_family": per_family,
            "parts_per_min_one_core": parts_per_min,
            "note": "make_part only (CSG, conversion, checks), median of 5 seeds per family",
        },
        "scans": {"per_preset": per_preset, "note": "scan_mesh on one part of every family, one core"},
        "sampling": {
            "surface_100k_median_s": statistics.median(surf_t),
            "occupancy_100k_median_s": statistics.median(occ_t),
            "inside_100k_gear_contains_embree_s": t_contains,
            "inside_100k_gear_winding_number_igl_s": t_winding,
            "inside_agreement": float((lab_contains == lab_winding).mean()),
        },
        "shards": {
            "seconds_per_shard_one_core": statistics.mean(shard_t),
            "shards_per_min_one_core": 60 / statistics.mean(shard_t),
            "shards_per_min_two_workers": 60 * summary["made"] / par_s,
            "mb_per_shard": statistics.mean(sizes) / 1e6,
            "contents": "mesh, 100k surface samples + normals, 100k occupancy samples, 5 presets x 2 scans",
        },
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    return result


if __name__ == "__main__":
    r = main()
    print(json.dumps({k: r[k] for k in ("machine", "sampling", "shards")}, indent=1))
    print(f"parts/min (one core): {r['parts']['parts_per_min_one_core']:.0f}")
    for k, v in r["scans"]["per_preset"].items():
        print(f"{k:16s} {v['scans_per_min']:.0f} scans/min, {v['points_per_view_median']:.0f} points/view")
