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

from bench.env import QUICK_RESULTS, RESULTS, ROOT, load_average, stamp, write_json
from bench.registry import BENCHES, Bench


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
