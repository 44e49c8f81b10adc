"""Parse speed and peak memory of ``models.io.read_cloud`` on 10-million-point binary PLY and LAS.

Usage: ``python bench/parse_speed.py [--points 10000000] [--repeats 3]``

Writes both files into a temporary directory (in a child process), then reads each one in a fresh
subprocess, so that the peak resident set size of that child (``VmHWM``, which unlike
``ru_maxrss`` does not inherit the parent's peak across ``exec``) measures the read alone:
interpreter + imports + the read; laspy is imported before the clock starts. Throughput = points / wall seconds of the ``read_cloud`` call (best of
``--repeats`` runs, each in its own process; the file is in the page cache after writing, so this
is parse speed, not disk speed). Goals: >= 20 M points/s, <= 1.5 GB peak.

Prints a markdown table and writes ``bench/results/parse_speed.json`` with the machine named.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from models.versions import cpu_model

ROOT = Path(__file__).resolve().parent.parent
GOAL_POINTS_PER_S = 20e6
GOAL_PEAK_BYTES = 1.5e9

_CHILD = r"""
import json, resource, sys, time
from models.io import read_cloud
import laspy  # imported before the clock starts: a one-time cost, not parse speed
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
cloud = read_cloud(sys.argv[1])
seconds = time.perf_counter() - t0
peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
# VmHWM is this process image's own high-water mark (ru_maxrss can carry the parent's across exec)
hwm_kib = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:"))
peak_kib = min(peak_kib, hwm_kib)
print(json.dumps({"points": len(cloud), "seconds": seconds, "peak_kib": peak_kib, "before_read_kib": base,
                  "format": cloud.source_format}))
"""


def write_files(folder: Path, n: int) -> dict[str, Path]:
    from models.io import write_cloud
    from models.io.las import write_las
    from models.structures import PointCloud

    rng = np.random.default_rng(0)
    points = (rng.random((n, 3), dtype=np.float32) * 100).astype(np.float32)
    cloud = PointCloud(points=points)
    paths = {"ply": folder / "bench.ply", "las": folder / "bench.las"}
    write_cloud(cloud, paths["ply"])
    # a georeferenced LAS (state-plane-like offset, 1 mm grid): exercises scale, offset and recentring
    geo = PointCloud(points=points, offset=np.array([636000.0, 849000.0, 400.0]))
    write_las(geo, paths["las"], scale=0.001)
    del points, cloud, geo
    return paths


def measure(path: Path, repeats: int) -> dict:
    runs = []
    for _ in range(repeats):
        out = subprocess.run(
            [sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, check=True, cwd=ROOT
        )
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    best = min(runs, key=lambda r: r["seconds"])
    return {
        "format": best["format"],
        "points": best["points"],
        "file_bytes": path.stat().st_size,
        "seconds_best": best["seconds"],
        "seconds_all": [r["seconds"] for r in runs],
        "points_per_s": best["points"] / best["seconds"],
        "peak_rss_bytes": max(r["peak_kib"] for r in runs) * 1024,
        "rss_before_read_bytes": best["before_read_kib"] * 1024,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "parse_speed.json")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        # written by a child so that this process stays small while the readers are measured
        subprocess.run(
            [sys.executable, "-c", f"from bench.parse_speed import write_files; from pathlib import Path; "
             f"write_files(Path({tmp!r}), {args.points})"],
            check=True, cwd=ROOT,
        )  # fmt: skip
        paths = {"ply": Path(tmp) / "bench.ply", "las": Path(tmp) / "bench.las"}
        write_seconds = time.perf_counter() - t0
        results = {name: measure(path, args.repeats) for name, path in paths.items()}
    report = {
        "machine": {
            "cpu": cpu_model(),
            "cores": _cores(),
            "python": platform.python_version(),
            "numpy": np.__version__,
        },
        "points": args.points,
        "repeats": args.repeats,
        "write_seconds_both": write_seconds,
        "goals": {"points_per_s": GOAL_POINTS_PER_S, "peak_rss_bytes": GOAL_PEAK_BYTES},
        "results": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"machine: {report['machine']['cpu']} ({report['machine']['cores']} cores)\n")
    print("| file | points | size (MB) | read s (best) | M points/s | peak RSS (MB) | goals met |")
    print("|---|---|---|---|---|---|---|")
    for name, r in results.items():
        ok = r["points_per_s"] >= GOAL_POINTS_PER_S and r["peak_rss_bytes"] <= GOAL_PEAK_BYTES
        print(
            f"| binary {name.upper()} | {r['points']:,} | {r['file_bytes'] / 1e6:.0f} | {r['seconds_best']:.3f} | "
            f"{r['points_per_s'] / 1e6:.1f} | {r['peak_rss_bytes'] / 1e6:.0f} | {'yes' if ok else 'no'} |"
        )
    print(f"\nwritten: {args.out.relative_to(ROOT) if args.out.is_relative_to(ROOT) else args.out}")


def _cores() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 0


if __name__ == "__main__":
    main()
