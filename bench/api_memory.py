"""The API's memory under concurrent large uploads, with and without the parse budget.

    python -m bench.api_memory [--clients 20] [--megabytes 50]

A scale-out API (uvicorn, PostgreSQL, Redis; no worker: jobs stay queued) gets ``clients``
simultaneous ``POST /reconstruct`` uploads of one binary PLY of about ``megabytes`` MB (every
point parsed before the 202). The API process's resident memory is sampled every 20 ms: at
rest before, the peak during, and 5 s after the last answer. Two runs in one measurement:
the shipped default ``parse_check_concurrency`` and, as the baseline, a budget as large as the
client count (every parse at once, as before the budget existed). Writes
``bench/results/api_memory.json`` and the table between the ``bench:api-memory`` markers of
docs/reliability.md.
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import psutil

from bench.env import RESULTS, ROOT, stamp, write_json
from tests.worker.stack import scale_out_stack
from worker.settings import Settings

OUT = RESULTS / "api_memory.json"
DOC = ROOT / "docs" / "reliability.md"
MARK_START, MARK_END = "<!-- bench:api-memory -->", "<!-- /bench:api-memory -->"
MIB = 1024**2


def ply_points(megabytes: float) -> int:
    """Points in ``write_ply``'s file of about ``megabytes`` MB (12 bytes each)."""
    return int(megabytes * 1e6 / 12)


def write_ply(path: Path, megabytes: float, seed: int = 0) -> Path:
    """A binary little-endian PLY of float32 xyz points on a noisy 0.3 m box, about ``megabytes`` MB."""
    count = ply_points(megabytes)
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.15, 0.15, size=(count, 3)).astype(np.float32)
    face = rng.integers(0, 3, count)
    points[np.arange(count), face] = np.sign(rng.standard_normal(count)).astype(np.float32) * 0.15
    header = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {count}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    ).encode()
    path.write_bytes(header + points.tobytes())
    return path


class RssSampler:
    """Resident memory of one process, sampled on a thread until ``stop``."""

    def __init__(self, pid: int, every_s: float = 0.02):
        self.process, self.every_s = psutil.Process(pid), every_s
        self.samples: list[tuple[float, int]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.samples.append((time.monotonic(), self.process.memory_info().rss))
            except psutil.Error:
                return
            time.sleep(self.every_s)

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def now(self) -> int:
        return self.process.memory_info().rss


def one_run(scan: Path, clients: int, concurrency: int, tmp: Path) -> dict:
    """``clients`` uploads at once against a fresh API whose parse budget is ``concurrency``."""
    with scale_out_stack(
        tmp, workers=0, parse_check_concurrency=concurrency, parse_check_wait_seconds=120
    ) as stack:
        api = stack.processes[0]
        with stack.client() as client:  # warm the app (imports, first connection) before the baseline
            client.get("/readyz")
        time.sleep(2)
        statuses: list[int] = []
        seconds: list[float] = []
        lock = threading.Lock()
        start = threading.Barrier(clients)

        def upload() -> None:
            with httpx.Client(base_url=stack.base_url, timeout=600) as client, scan.open("rb") as fh:
                start.wait()
                t = time.perf_counter()
                r = client.post("/reconstruct", files={"file": (scan.name, fh)}, data={"method": "poisson"})
                with lock:
                    statuses.append(r.status_code)
                    seconds.append(time.perf_counter() - t)

        with RssSampler(api.pid) as sampler:
            before = sampler.now()
            threads = [threading.Thread(target=upload) for _ in range(clients)]
            began = time.perf_counter()
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            wall = time.perf_counter() - began
            time.sleep(5)
            after = sampler.now()
        peak = max(rss for _, rss in sampler.samples)
    return {
        "parse_check_concurrency": concurrency,
        "clients": clients,
        "statuses": {str(s): statuses.count(s) for s in sorted(set(statuses))},
        "rss_before_mib": round(before / MIB),
        "rss_peak_mib": round(peak / MIB),
        "rss_after_5s_mib": round(after / MIB),
        "wall_seconds": round(wall, 1),
        "slowest_answer_seconds": round(max(seconds), 1),
    }


PARSE_PEAK_SCRIPT = """
import sys, threading, time
from pathlib import Path
import psutil
from worker.settings import Settings
from worker.submit import inspect_input, parse_slot
import models.io, models.preprocess
settings = Settings(data_dir=Path(sys.argv[2]))
path, warm = Path(sys.argv[1]), Path(sys.argv[3])
# a small parse first: the modules a parse imports on first use are not the upload's cost
with parse_slot(settings):
    inspect_input(warm, warm.name, warm.stat().st_size, settings)
me = psutil.Process()

def private():
    # resident memory not backed by a file: the scan's memory map is page cache, not the parse's
    info = me.memory_info()
    return info.rss - info.shared

before = private()
peak = [before]
done = threading.Event()

def sample():
    while not done.is_set():
        peak[0] = max(peak[0], private())
        time.sleep(0.005)

sampler = threading.Thread(target=sample)
sampler.start()
with parse_slot(settings):
    inspect_input(path, path.name, path.stat().st_size, settings)
done.set()
sampler.join()
print(max(0, peak[0] - before))
"""


def parse_peak_mib(scan: Path, tmp: Path) -> int:
    """Peak memory one pre-202 parse of ``scan`` adds to a process (a fresh one, imports done)."""
    import subprocess
    import sys

    warm = write_ply(tmp / "warm-up.ply", 0.1)
    run = subprocess.run(
        [sys.executable, "-c", PARSE_PEAK_SCRIPT, str(scan), str(tmp), str(warm)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    return round(int(run.stdout.strip()) / MIB)


def table(result: dict) -> str:
    lines = [
        f"{result['clients']} simultaneous `POST /reconstruct` uploads of one {result['file_mb']:.0f} MB binary "
        f"PLY ({result['points']:,} points, every one parsed before the 202), scale-out API (uvicorn, "
        f"PostgreSQL, Redis, no worker); API process RSS sampled every 20 ms; machine: "
        f"{result['machine'].get('cpu', '?')}, {result['machine'].get('cores', '?')} cores. "
        "Generated by `python -m bench.api_memory`.",
        "",
        "| parse budget | answers | RSS at rest | peak | 5 s after | all answered in | slowest answer |",
        "|---|---|---|---|---|---|---|",
    ]
    for run in result["runs"]:
        label = f"{run['parse_check_concurrency']}"
        if run["parse_check_concurrency"] == result["default_concurrency"]:
            label += " (default)"
        else:
            label += " (every parse at once: the baseline)"
        answers = ", ".join(f"{n} x {s}" for s, n in run["statuses"].items())
        lines.append(
            f"| {label} | {answers} | {run['rss_before_mib']} MiB | {run['rss_peak_mib']} MiB | "
            f"{run['rss_after_5s_mib']} MiB | {run['wall_seconds']} s | {run['slowest_answer_seconds']} s |"
        )
    if result.get("per_parse"):
        lines += [
            "",
            "What one parse adds to a process's peak private memory (resident, not file-backed: the scan's "
            "memory map is page cache), by upload size, in a warmed-up process; the API's peak is about its "
            "resting size plus `parse_check_concurrency` times this:",
            "",
            "| upload | points | one parse adds |",
            "|---|---|---|",
        ]
        for row in result["per_parse"]:
            lines.append(f"| {row['file_mb']:.0f} MB | {row['points']:,} | {row['peak_mib']} MiB |")
    return "\n".join(lines)


def publish(result: dict, doc: Path = DOC) -> None:
    text = doc.read_text()
    head, rest = text.split(MARK_START, 1)
    _, tail = rest.split(MARK_END, 1)
    doc.write_text(f"{head}{MARK_START}\n{table(result)}\n{MARK_END}{tail}")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--megabytes", type=float, default=50.0)
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--no-docs", action="store_true", help="write the JSON only")
    parser.add_argument(
        "--per-parse-mb", default="10,50,200", help="upload sizes (MB) whose single-parse peak is measured"
    )
    args = parser.parse_args(argv)
    default = Settings.model_fields["parse_check_concurrency"].default
    with tempfile.TemporaryDirectory() as tmp:
        scan = write_ply(Path(tmp) / "scan.ply", args.megabytes)
        runs = [
            one_run(scan, args.clients, concurrency, Path(tmp) / f"run{concurrency}")
            for concurrency in (default, args.clients)
        ]
        per_parse = []
        for size in (float(x) for x in args.per_parse_mb.split(",") if x.strip()):
            sized = write_ply(Path(tmp) / f"parse-{size:g}.ply", size)
            per_parse.append(
                {
                    "file_mb": sized.stat().st_size / 1e6,
                    "points": ply_points(size),
                    "peak_mib": parse_peak_mib(sized, Path(tmp)),
                }
            )
            sized.unlink()
        result = {
            "bench": "api_memory",
            "per_parse": per_parse,
            **stamp(),
            "file_mb": scan.stat().st_size / 1e6,
            "points": ply_points(args.megabytes),
            "clients": args.clients,
            "default_concurrency": default,
            "runs": runs,
        }
    write_json(args.out, result)
    if not args.no_docs:
        publish(result)
    print(table(result))
    return result


if __name__ == "__main__":
    main()
