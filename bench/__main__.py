"""Run the benchmarks: ``python -m bench all [--quick]``, ``python -m bench <name> [--quick]``.

    python -m bench list                 # the registered benchmarks and their quick settings
    python -m bench all --quick          # every bench with a quick setting (~10 min on 2 shared cores)
    python -m bench quality --quick      # one bench
    python -m bench all                  # full mode (hours on 2 cores)
    python -m bench report               # only regenerate docs/benchmarks.md from the results

Each bench runs as its own child process (``python -m bench.<module> <args>``): the benches use
different command-line libraries, and a child keeps one bench's memory and imports out of the
next one's numbers. Full mode runs a bench with its own defaults, so it writes where it always
writes (``bench/results/<name>.json``). Quick mode passes the bench's small settings and points
its JSON into ``bench/results/quick/``, so a smoke run never replaces a full run's committed
numbers; ``bench/report.py`` shows a quick result only where no full one exists, labelled as
such. A bench without a quick setting (or whose quick run would overwrite a document it owns) is
skipped in quick mode with the reason printed and recorded.

Every run is recorded in ``runs.json`` next to the results (machine: lscpu model, cores, GPU;
commit; load average before and after; command; exit status; wall seconds), whatever format the
bench's own JSON has. After ``all`` the report is regenerated.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import time
from dataclasses import dataclass

from bench.env import QUICK_RESULTS, RESULTS, ROOT, load_average, stamp, write_json


@dataclass(frozen=True)
class Bench:
    """One registered benchmark."""

    module: str
    """``bench.<module>`` is run as ``python -m``"""
    summary: str
    """what it measures, one line"""
    result: str
    """its JSON file name under ``bench/results/``"""
    quick_args: tuple[str, ...] | None
    """arguments of the quick mode (without the output option); None: no quick mode"""
    full_args: tuple[str, ...] = ()
    """arguments of the full mode (its own defaults when empty)"""
    out_option: str | None = "--out"
    """the option that sets its JSON path (quick mode redirects it); None: fixed path"""
    skip_quick: str = ""
    """why it has no quick mode (printed and recorded when skipped)"""
    quick_timeout_s: float = 900.0
    full_timeout_s: float = 6 * 3600.0


BENCHES: dict[str, Bench] = {
    "parse_speed": Bench(
        "parse_speed",
        "I/O: PLY and LAS parse speed and peak memory",
        "parse_speed.json",
        quick_args=("--points", "200000", "--repeats", "1"),
    ),
    "meshing": Bench(
        "meshing",
        "dense vs coarse-to-fine meshing: queries and seconds",
        "meshing.json",
        quick_args=("--resolutions", "64", "--shapes", "sphere,mlp"),
    ),
    "baselines": Bench(
        "baselines",
        "classical methods on primitives, synthetic parts and the T-LESS sample",
        "baselines.json",
        # alpha is left out of the quick run: its ladder costs ~15 s per 20k-point primitive here,
        # and bench.quality runs it on the same parts anyway
        quick_args=(
            "--parts",
            "1",
            "--presets",
            "clean",
            "--resolution",
            "64",
            "--metric-points",
            "10000",
            "--methods",
            "poisson",
            "ball-pivoting",
        ),
    ),
    "quality": Bench(
        "quality",
        "every registered method on the test split x scanner presets and the real samples",
        "quality.json",
        quick_args=("--quick",),
    ),
    "robustness": Bench(
        "robustness",
        "metrics as noise, outliers and missing data grow, per method",
        "robustness.json",
        quick_args=("--quick",),
    ),
    "scale": Bench(
        "scale",
        "load -> preprocess -> reconstruct seconds and peak memory, 1k to 10M points; threads 1 vs 2",
        "scale.json",
        quick_args=("--quick",),
    ),
    "quality_network": Bench(
        "quality_network",
        "the occupancy network against screened Poisson on the test split (network engineer's)",
        "quality_network.json",
        quick_args=("--limit", "2", "--n-samples", "20000", "--resolution", "64"),
    ),
    "refine_variants": Bench(
        "refine_variants",
        "post-processing variants of one learned reconstruction per input (val split), with Poisson",
        "refine_variants.json",
        quick_args=("--quick",),
    ),
    "decoder_speed": Bench(
        "decoder_speed",
        "occupancy decoding on the CPU: pass size and bf16 vs fp32, seconds and mesh metrics",
        "decoder_speed.json",
        quick_args=("--parts", "0", "--resolution", "64", "--metric-points", "10000"),
    ),
    "export_lod": Bench(
        "export_lod",
        "LOD faces, file sizes, Chamfer to full resolution, export seconds",
        "export_lod.json",
        quick_args=("--resolutions", "64", "--samples", "obj_06.stl", "--n-samples", "20000"),
    ),
    "data_speed": Bench(
        "data_speed",
        "synthetic parts, scans and shards per minute",
        "data_speed.json",
        quick_args=None,
        out_option=None,
        skip_quick="its main has no size options (2-3 minutes of both cores)",
    ),
    "train_sweep": Bench(
        "train_sweep",
        "seconds per training step of the network presets, fp32 vs bf16",
        "train_sweep.json",
        quick_args=None,
        full_args=("--out", "bench/results/train_sweep.json"),
        out_option=None,
        skip_quick="trains eight fixed configurations; it would compete with a training run",
    ),
    "completion": Bench(
        "completion",
        "stage 1: completion Chamfer per preset; two-stage vs one-stage reconstruction (network engineer's)",
        "completion.json",
        quick_args=("--quick", "--limit", "2", "--pairs-per-preset", "1", "--reconstruct", "0"),
    ),
    "scene_scale": Bench(
        "scene_scale",
        "scene stages vs scan size, tiled reconstruction vs asset size, object separation",
        "scene_scale.json",
        quick_args=("--quick", "--figures", "bench/results/quick"),  # figures beside the quick JSON
    ),
    "chaos": Bench(
        "chaos",
        "worker kills and broker restarts under load, every job audited (writes docs/reliability.md)",
        "reliability_chaos.json",
        quick_args=(
            "--jobs",
            "20",
            "--clients",
            "4",
            "--kills",
            "2",
            "--kill-every",
            "3",
            "--broker-jobs",
            "10",
            "--no-write",
        ),
        out_option=None,
    ),
    "service_load": Bench(
        "service_load",
        "jobs per minute, latency percentiles, overhead over the CLI (writes docs/service.md)",
        "",
        quick_args=None,
        out_option=None,
        skip_quick="it writes its table into docs/service.md; a quick run would replace the full numbers there",
    ),
}


def command(bench: Bench, quick: bool) -> list[str] | None:
    """The child's command line, or None when ``bench`` has no such mode."""
    base = [sys.executable, "-m", f"bench.{bench.module}"]
    if not quick:
        return base + list(bench.full_args)
    if bench.quick_args is None:
        return None
    # a bench without an output option gets quick settings that do not write (see BENCHES)
    args = list(bench.quick_args)
    if bench.out_option:
        args += [bench.out_option, str(QUICK_RESULTS / bench.result)]
    return base + args


def _record(quick: bool, name: str, entry: dict) -> None:
    path = (QUICK_RESULTS if quick else RESULTS) / "runs.json"
    runs = json.loads(path.read_text()) if path.exists() else {}
    runs[name] = entry
    write_json(path, runs)


def run_bench(name: str, quick: bool) -> dict:
    """Run one bench in a child process; the run record (also written to ``runs.json``)."""
    bench = BENCHES[name]
    cmd = command(bench, quick)
    entry: dict = {"mode": "quick" if quick else "full", **stamp()}
    if importlib.util.find_spec(f"bench.{bench.module}") is None:
        entry["status"] = "not present"
    elif cmd is None:
        entry["status"] = f"skipped: {bench.skip_quick}"
    if "status" in entry:
        print(f"== {name}: {entry['status']}", flush=True)
        _record(quick, name, entry)
        return entry
    entry["command"] = " ".join(["python", *cmd[1:]])
    print(f"== {name}: {entry['command']}", flush=True)
    t0 = time.perf_counter()
    timeout = bench.quick_timeout_s if quick else bench.full_timeout_s
    try:
        rc = subprocess.run(cmd, cwd=ROOT, timeout=timeout).returncode
        entry["status"] = "ok" if rc == 0 else f"failed (exit {rc})"
    except subprocess.TimeoutExpired:
        entry["status"] = f"timeout after {timeout:.0f} s"
    entry["wall_seconds"] = round(time.perf_counter() - t0, 1)
    entry["load_average_after"] = load_average()
    if bench.result and (bench.out_option or not quick):
        entry["result"] = str(((QUICK_RESULTS if quick else RESULTS) / bench.result).relative_to(ROOT))
    print(f"== {name}: {entry['status']} in {entry['wall_seconds']} s", flush=True)
    _record(quick, name, entry)
    return entry


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument("name", help="all | list | report | " + " | ".join(BENCHES))
    parser.add_argument(
        "--quick", action="store_true", help="small settings; results in bench/results/quick/"
    )
    parser.add_argument("--no-report", action="store_true", help="do not regenerate docs/benchmarks.md")
    args = parser.parse_args(argv)
    if args.name == "list":
        for name, b in BENCHES.items():
            quick = " ".join(b.quick_args) if b.quick_args is not None else f"(no quick mode: {b.skip_quick})"
            print(f"{name:<16} {b.summary}\n{'':<16} quick: {quick}")
        return 0
    if args.name == "report":
        from bench.report import main as report_main

        report_main([])
        return 0
    if args.name != "all" and args.name not in BENCHES:
        parser.error(f"unknown benchmark {args.name!r}; one of: all, list, report, {', '.join(BENCHES)}")
    names = list(BENCHES) if args.name == "all" else [args.name]
    t0 = time.perf_counter()
    entries = {n: run_bench(n, args.quick) for n in names}
    print(f"\n{len(names)} bench(es) in {time.perf_counter() - t0:.0f} s:")
    for n, e in entries.items():
        print(f"  {n:<16} {e['status']}")
    if not args.no_report:
        from bench.report import main as report_main

        report_main([])
    failed = [n for n, e in entries.items() if e["status"].startswith(("failed", "timeout"))]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
