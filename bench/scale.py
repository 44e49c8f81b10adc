"""Speed and memory against input size: load -> preprocess -> reconstruct, each run in a fresh process.

    python -m bench.scale --quick      # 1k ... 1M points (cap 50k), poisson + networks; threads 1 vs 2 at 10k
    python -m bench.scale              # 1k ... 10M points, five methods (FULL); threads 1 vs 2
    python -m bench.scale --methods all # every registered method
    python -m bench.scale --sizes 1000,100000 --methods poisson --no-cap

Input: area-uniform samples of a test-split part's CAD surface (flange, test index 3, mm) with
Gaussian noise of 0.05 % of the bounding-box diagonal, no normals, no scanner poses (so methods
that need normals pay for estimating and orienting them), written once per size as a binary
PLY into a temporary folder. Each (size, method, threads) then runs in its own child process
(``python -m bench.scale --child ...``): the imports happen before any clock starts, then
``models.io.read_cloud`` (**load**) and ``models.reconstruct.reconstruct`` with the method's own
defaults and ``max_points`` (the shipped default 200 000 unless ``--no-cap``): **preprocess** is
the pipeline's subsample + validate + clean + normalise + normals stages, **reconstruct** the
method itself, **metrics** the always-on mesh quality and input fidelity. Peak memory is the
child's ``VmHWM`` (resident high-water mark of that process alone, interpreter and imports
included; the RSS after the imports is recorded beside it). Threads: ``OMP_NUM_THREADS``,
``MKL_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` and ``torch.set_num_threads`` in the child.

The fitted slope is the least-squares slope of log(seconds) (or log(peak bytes)) against
log(points) over the sizes that ran: 1 means linear. With the 200k cap the reconstruct stage
flattens above 200k by design; ``--no-cap`` measures the methods themselves. The machine is
shared: read the seconds as "on this machine at this load", and the 1-vs-2-thread ratio only
within one run. Writes ``bench/results/scale.json`` and ``docs/figures/scale_loglog.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bench.env import FIGURES, RESULTS, ROOT, publish, pyplot, resolve_device, stamp

OUT = RESULTS / "scale.json"
PREPROCESS_STAGES = ("subsample", "validate", "clean", "normalise", "normals")
STAGE_SERIES = ("load", "preprocess", "reconstruct", "total")


@dataclass(frozen=True)
class ScaleConfig:
    """Sizes, methods and threads of one run."""

    sizes: tuple[int, ...] = (1_000, 10_000, 100_000, 1_000_000, 10_000_000)
    """input points"""
    methods: tuple[str, ...] | None = None
    """None: every registered method"""
    threads: tuple[int, ...] = (2,)
    """thread counts every size runs with"""
    thread_sizes: tuple[int, ...] = (100_000,)
    """sizes that additionally run with every count of ``compare_threads``"""
    compare_threads: tuple[int, ...] = (1, 2)
    max_points: int | None = 200_000
    """the pipeline's subsample cap (its shipped default); None: every point"""
    resolution: int = 128
    device: str = "cpu"
    """torch device of the learned methods (``--device auto``: cuda when torch sees one)"""
    timeout_s: float = 1800.0
    """a child running longer is killed and recorded as a timeout"""


QUICK = ScaleConfig(
    sizes=(1_000, 10_000, 100_000, 1_000_000),
    methods=("poisson", "c2r3d-nocomplete", "c2r3d"),
    thread_sizes=(10_000,),
    max_points=50_000,
    resolution=64,
    timeout_s=300.0,
)
#: one line per kind of method: the classical baseline and the fastest classical one, and the
#: two learned stages (the ablations time like c2r3d-nocomplete: same decoder, same grid)
FULL = ScaleConfig(methods=("poisson", "ball-pivoting", "implicit-hoppe", "c2r3d-nocomplete", "c2r3d"))

_THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def make_input(n: int, folder: Path, seed: int = 0) -> Path:
    """A binary PLY of ``n`` noisy surface samples of the test flange (mm), written into ``folder``."""
    import trimesh

    from models.data.generate import part_of
    from models.data.parts import make_part
    from models.io import write_cloud
    from models.structures import PointCloud

    family, part_seed = part_of("test", 3)
    mesh = make_part(family, part_seed)
    rng = np.random.default_rng(seed)
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    diag = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    pts = pts + rng.normal(0.0, 0.0005 * diag, pts.shape)
    path = folder / f"flange_{n}.ply"
    write_cloud(PointCloud(points=pts.astype(np.float32), units="mm"), path)
    return path


def _vm(key: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return 0


def child(
    path: Path, method: str, threads: int, max_points: int | None, resolution: int, device: str
) -> dict:
    """Runs in the child process: imports, then the timed load and pipeline (see the docstring)."""
    import torch

    torch.set_num_threads(threads)
    from models.io import read_cloud
    from models.pipeline import ReconstructOptions, get_method
    from models.reconstruct import reconstruct

    get_method(method)  # registry imports (torch, open3d) before the clock
    import open3d  # noqa: F401 - imported before the clock: a one-time cost, not scaling

    rss_imports = _vm("VmRSS")
    t0 = time.perf_counter()
    cloud = read_cloud(path, units="mm")
    load_s = time.perf_counter() - t0
    options = ReconstructOptions(method=method, resolution=resolution, max_points=max_points, device=device)
    result = reconstruct(cloud, options)
    t = result.timings
    return {
        "load": load_s,
        "preprocess": sum(t.get(s, 0.0) for s in PREPROCESS_STAGES),
        "reconstruct": t["reconstruct"],
        "metrics": t.get("metrics", 0.0) + t.get("denormalise", 0.0),
        "total": load_s + t["total"],
        "stages": dict(t),
        "used_points": result.metrics["used_points"],
        "faces": result.metrics["mesh"]["faces"],
        "watertight": bool(result.metrics["mesh"]["watertight"]),
        "peak_rss_bytes": _vm("VmHWM"),
        "rss_after_imports_bytes": rss_imports,
    }


def run_child(path: Path, n: int, method: str, threads: int, config: ScaleConfig) -> dict:
    """Start one child, wait (bounded), parse its last JSON line; a row in every case."""
    env = dict(os.environ, **{k: str(threads) for k in _THREAD_ENV})
    cmd = [
        sys.executable,
        "-m",
        "bench.scale",
        "--child",
        str(path),
        method,
        str(threads),
        str(config.max_points or 0),
        str(config.resolution),
        config.device,
    ]
    row: dict = {"points": n, "method": method, "threads": threads, "max_points": config.max_points}
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=config.timeout_s
        )
    except subprocess.TimeoutExpired:
        row.update(status=f"timeout after {config.timeout_s:.0f} s")
        return row
    row["wall_s"] = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        row.update(status=f"failed (exit {proc.returncode}): {tail[0][:200]}")
        return row
    out = json.loads(lines[-1])
    if "error" in out:
        row.update(status=out["error"])
        return row
    row.update(status="ok", **out)
    return row


def fit_slope(xs: list[float], ys: list[float]) -> float | None:
    """Least-squares slope of log(y) against log(x); None with fewer than two positive points."""
    pairs = [(x, y) for x, y in zip(xs, ys, strict=True) if x and y and x > 0 and y > 0]
    if len(pairs) < 2:
        return None
    lx, ly = np.log([p[0] for p in pairs]), np.log([p[1] for p in pairs])
    return float(np.polyfit(lx, ly, 1)[0])


def slopes(rows: list[dict], threads: int) -> dict:
    """``{method: {series: slope}}`` over the ok rows with ``threads``."""
    out: dict = {}
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = sorted(
            (r for r in rows if r["method"] == method and r["threads"] == threads and r["status"] == "ok"),
            key=lambda r: r["points"],
        )
        xs = [r["points"] for r in mine]
        out[method] = {s: fit_slope(xs, [r[s] for r in mine]) for s in STAGE_SERIES}
        out[method]["peak_rss_bytes"] = fit_slope(xs, [r["peak_rss_bytes"] for r in mine])
        # what the data costs: the interpreter and its imports (~0.5 GB) hide it in the raw peak
        out[method]["peak_above_imports"] = fit_slope(
            xs, [r["peak_rss_bytes"] - r["rss_after_imports_bytes"] for r in mine]
        )
    return out


def evaluate(config: ScaleConfig, progress=print) -> dict:
    from bench.quality import QualityConfig, _method_names

    t0 = time.perf_counter()
    run_stamp = stamp()
    methods = _method_names(QualityConfig(methods=config.methods))
    rows = []
    unavailable: dict[str, str] = {}
    with tempfile.TemporaryDirectory(prefix="c2r3d-scale-") as tmp:
        for n in config.sizes:
            path = make_input(n, Path(tmp))
            counts = list(config.threads)
            if n in config.thread_sizes:
                counts += [t for t in config.compare_threads if t not in counts]
            for method in methods:
                for threads in counts:
                    if method in unavailable:
                        # its first child said so: no need to start one per size to hear it again
                        row = {
                            "points": n,
                            "method": method,
                            "threads": threads,
                            "status": unavailable[method],
                        }
                    else:
                        row = run_child(path, n, method, threads, config)
                        if row["status"] == "weights unavailable":
                            unavailable[method] = row["status"]
                    rows.append(row)
                    progress(
                        f"{n:>9,} pts {method:<18} {threads} thr {row['status']:<14} "
                        + (
                            f"load {row['load']:.2f} s, pre {row['preprocess']:.2f} s, rec {row['reconstruct']:.2f} s, "
                            f"peak {row['peak_rss_bytes'] / 1e6:.0f} MB"
                            if row["status"] == "ok"
                            else ""
                        )
                    )
            path.unlink()
    main_threads = config.threads[0]
    return {
        "bench": "scale",
        **run_stamp,
        "load_average_after": stamp()["load_average"],
        "wall_seconds": time.perf_counter() - t0,
        "config": {
            "sizes": list(config.sizes),
            "methods": methods,
            "threads": list(config.threads),
            "thread_sizes": list(config.thread_sizes),
            "compare_threads": list(config.compare_threads),
            "max_points": config.max_points,
            "resolution": config.resolution,
            "device": config.device,
        },
        "input": "noisy area-uniform samples of the test flange's CAD surface (mm), no normals, binary PLY",
        "baseline": "screened Poisson (poisson); the paper's figure to beat is 13.2 s per object on an RTX 4070",
        "rows": rows,
        "slopes": slopes(rows, main_threads),
        "slope_threads": main_threads,
        "thread_ratio": thread_ratio(rows, config),
    }


def thread_ratio(rows: list[dict], config: ScaleConfig) -> list[dict]:
    """Seconds with 1 thread / seconds with 2, per method and size of ``thread_sizes`` (same run)."""
    out = []
    lo, hi = min(config.compare_threads), max(config.compare_threads)
    for n in config.thread_sizes:
        for method in dict.fromkeys(r["method"] for r in rows):
            a = next(
                (
                    r
                    for r in rows
                    if (r["points"], r["method"], r["threads"], r["status"]) == (n, method, lo, "ok")
                ),
                None,
            )
            b = next(
                (
                    r
                    for r in rows
                    if (r["points"], r["method"], r["threads"], r["status"]) == (n, method, hi, "ok")
                ),
                None,
            )
            if a and b:
                out.append(
                    {
                        "points": n,
                        "method": method,
                        "threads": [lo, hi],
                        **{f"{s}_ratio": (a[s] / b[s] if b[s] else None) for s in STAGE_SERIES},
                    }
                )
    return out


def markdown(result: dict) -> str:
    th = result.get("slope_threads", 2)
    lines = [
        "| points | method | threads | load s | preprocess s | reconstruct s | total s | used points | peak MB "
        "| peak - imports MB | status |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        if r["status"] != "ok":
            lines.append(
                f"| {r['points']:,} | {r['method']} | {r['threads']} | | | | | | | | {r['status']} |"
            )
            continue
        lines.append(
            f"| {r['points']:,} | {r['method']} | {r['threads']} | {r['load']:.2f} | {r['preprocess']:.2f} | "
            f"{r['reconstruct']:.2f} | {r['total']:.2f} | {r['used_points']:,} | {r['peak_rss_bytes'] / 1e6:.0f} | "
            f"{(r['peak_rss_bytes'] - r['rss_after_imports_bytes']) / 1e6:.0f} | ok |"
        )
    lines += [
        "",
        f"Fitted log-log slopes ({th} threads; 1 = linear in the input size):",
        "",
        "| method | load | preprocess | reconstruct | total | peak memory | peak - imports |",
        "|---|---|---|---|---|---|---|",
    ]

    def f(x):
        return "–" if x is None else f"{x:.2f}"

    for method, s in result["slopes"].items():
        lines.append(
            f"| {method} | {f(s['load'])} | {f(s['preprocess'])} | {f(s['reconstruct'])} | {f(s['total'])} | "
            f"{f(s['peak_rss_bytes'])} | {f(s.get('peak_above_imports'))} |"
        )
    if result.get("thread_ratio"):
        lines += [
            "",
            "Seconds with 1 thread / seconds with 2 threads (same run):",
            "",
            "| points | method | load | preprocess | reconstruct | total |",
            "|---|---|---|---|---|---|",
        ]
        for t in result["thread_ratio"]:
            lines.append(
                f"| {t['points']:,} | {t['method']} | {f(t['load_ratio'])} | {f(t['preprocess_ratio'])} | "
                f"{f(t['reconstruct_ratio'])} | {f(t['total_ratio'])} |"
            )
    return "\n".join(lines)


def plots(result: dict, figures: Path = FIGURES, stem: str = "scale") -> list[Path]:
    """``scale_loglog.png``: seconds per stage and peak memory against points, log-log, with slopes."""
    plt = pyplot()
    th = result.get("slope_threads", 2)
    ok = [r for r in result["rows"] if r["status"] == "ok" and r["threads"] == th]
    if not ok:
        return []
    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(13, 4.8))
    # one colour per method, one line style per stage
    for i, method in enumerate(dict.fromkeys(r["method"] for r in ok)):
        colour = f"C{i}"
        mine = sorted((r for r in ok if r["method"] == method), key=lambda r: r["points"])
        xs = [r["points"] for r in mine]
        for series, style in zip(STAGE_SERIES, ("--", ":", "-.", "-"), strict=True):
            slope = result["slopes"].get(method, {}).get(series)
            label = f"{method} {series}" + (f" (slope {slope:.2f})" if slope is not None else "")
            ax_t.loglog(
                xs, [max(r[series], 1e-4) for r in mine], style, color=colour, marker="o", label=label
            )
        for key, style, what in (
            ("peak_rss_bytes", "-", "peak RSS"),
            ("peak_above_imports", "--", "peak - imports"),
        ):
            mslope = result["slopes"].get(method, {}).get(key)
            values = [
                (r["peak_rss_bytes"] - (r["rss_after_imports_bytes"] if key == "peak_above_imports" else 0))
                / 1e6
                for r in mine
            ]
            ax_m.loglog(
                xs,
                [max(v, 1e-3) for v in values],
                style,
                color=colour,
                marker="o",
                label=f"{method} {what}" + (f" (slope {mslope:.2f})" if mslope is not None else ""),
            )
    ax_t.set_xlabel("input points")
    ax_t.set_ylabel("seconds")
    ax_t.grid(alpha=0.3, which="both")
    ax_t.legend(fontsize=7)
    ax_m.set_xlabel("input points")
    ax_m.set_ylabel("peak resident memory (MB)")
    ax_m.grid(alpha=0.3, which="both")
    ax_m.legend(fontsize=7)
    cap = result["config"].get("max_points")
    fig.suptitle(
        f"Scale, {th} threads, max_points={cap}; {result['machine']['cpu']}; commit {result.get('commit')}",
        fontsize=10,
    )
    fig.tight_layout()
    figures.mkdir(parents=True, exist_ok=True)
    path = figures / f"{stem}_loglog.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return [path]


def _child_main(argv: list[str]) -> None:
    path, method, threads, max_points, resolution, device = argv
    from models.errors import C2R3DError

    try:
        out = child(Path(path), method, int(threads), int(max_points) or None, int(resolution), device)
    except C2R3DError as exc:
        # a typed failure (e.g. weights unavailable) is a result, not a crash
        out = {"error": "weights unavailable" if exc.code == "weights_unavailable" else f"failed: {exc.code}"}
    print(json.dumps(out))


def main(argv: list[str] | None = None) -> dict | None:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        _child_main(argv[1:])
        return None
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--sizes", help="comma-separated input sizes")
    parser.add_argument("--methods", help="comma-separated method names, or 'all' (default: FULL's)")
    parser.add_argument("--no-cap", action="store_true", help="max_points=None: reconstruct every point")
    parser.add_argument("--device", default="auto", help="cpu | cuda | auto (cuda when torch sees a GPU)")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--figures", type=Path, default=FIGURES)
    args = parser.parse_args(argv)
    config = QUICK if args.quick else FULL
    if args.sizes:
        config = replace(config, sizes=tuple(int(float(x)) for x in args.sizes.split(",")))
    if args.methods == "all":
        config = replace(config, methods=None)
    elif args.methods:
        config = replace(config, methods=tuple(args.methods.split(",")))
    config = replace(config, device=resolve_device(args.device))
    if args.no_cap:
        config = replace(config, max_points=None)
    result = evaluate(config)
    return publish(result, args, plots, markdown)


if __name__ == "__main__":
    main()
