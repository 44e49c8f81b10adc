"""Service benchmark: submission latency and throughput with 10 concurrent clients, embedded and
scale-out modes, and the service's overhead over the CLI for the same job, in one run.

    python bench/service_load.py [--clients 10] [--jobs-per-client 3] [--points 2000]

Writes the table between the ``bench:service`` markers of docs/service.md and prints it.
Modes: ``embedded`` = ``c2r3d serve`` (embedded Redis, SQLite); ``scale-out`` = uvicorn + one
``python -m worker`` on the machine's Redis and a fresh PostgreSQL database. Both run one worker
process with concurrency 1, method ``ball-pivoting``, on the same synthetic 2000-point sphere.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Annotated

import typer

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.worker.helpers import write_scan  # noqa: E402
from tests.worker.stack import embedded_stack, scale_out_stack  # noqa: E402

METHOD = "ball-pivoting"
MARK_START, MARK_END = "<!-- bench:service -->", "<!-- /bench:service -->"


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q * (len(ordered) - 1))))]


def machine() -> str:
    model = next(
        (
            line.split(":", 1)[1].strip()
            for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines()
            if line.startswith("Model name")
        ),
        "?",
    )
    return (
        f"{model}, {subprocess.run(['nproc'], capture_output=True, text=True).stdout.strip()} cores, "
        f"Python {platform.python_version()}"
    )


def load(stack, scan: bytes, clients: int, per_client: int) -> dict:
    """``clients`` threads each submit ``per_client`` jobs back to back; then wait for all of them."""
    latencies, ids, errors = [], [], []
    lock = threading.Lock()

    def client_loop(index: int) -> None:
        with stack.client() as c:
            for j in range(per_client):
                t0 = time.perf_counter()
                r = c.post(
                    "/reconstruct", files={"file": (f"c{index}-{j}.ply", scan)}, data={"method": METHOD}
                )
                elapsed = time.perf_counter() - t0
                with lock:
                    if r.status_code == 202:
                        latencies.append(elapsed)
                        ids.append(r.json()["id"])
                    else:
                        errors.append(r.text[:200])

    started = time.perf_counter()
    threads = [threading.Thread(target=client_loop, args=(i,)) for i in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    with stack.client() as c:
        finished = [stack.wait(job_id, timeout=900, client=c) for job_id in ids]
    wall = time.perf_counter() - started
    ok = [j for j in finished if j["status"] == "succeeded"]
    return {
        "submitted": len(ids),
        "refused": len(errors),
        "succeeded": len(ok),
        "submit_p50_ms": 1000 * statistics.median(latencies),
        "submit_p95_ms": 1000 * percentile(latencies, 0.95),
        "wall_s": wall,
        "jobs_per_min": 60 * len(ok) / wall,
        "pipeline_mean_s": statistics.mean(j["timings"]["total"] for j in ok),
    }


def single_job(stack, scan: bytes) -> tuple[float, float]:
    """Seconds from POST to the downloaded mesh.glb for one job on a warm, idle service."""
    with stack.client() as c:
        t0 = time.perf_counter()
        job = c.post("/reconstruct", files={"file": ("one.ply", scan)}, data={"method": METHOD}).json()
        done = stack.wait(job["id"], client=c, timeout=300)
        c.get(done["links"]["mesh.glb"]).raise_for_status()
        return time.perf_counter() - t0, done["timings"]["total"]


def cli_job(scan_path: Path, out: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [
            str(Path(sys.executable).with_name("c2r3d")),
            "reconstruct",
            str(scan_path),
            "-o",
            str(out),
            "--method",
            METHOD,
        ],
        check=True,
        capture_output=True,
        timeout=600,
    )
    return time.perf_counter() - t0


def in_process_job(scan_path: Path) -> float:
    from models.io import read_cloud, write_mesh
    from models.pipeline import ReconstructOptions
    from models.reconstruct import reconstruct

    t0 = time.perf_counter()
    result = reconstruct(read_cloud(scan_path), ReconstructOptions(method=METHOD))
    write_mesh(result.mesh, scan_path.with_suffix(".glb"), format="glb")
    return time.perf_counter() - t0


def main(
    clients: Annotated[int, typer.Option(help="concurrent submitting clients")] = 10,
    jobs_per_client: Annotated[int, typer.Option(help="jobs each client submits back to back")] = 3,
    points: Annotated[int, typer.Option(help="points of the synthetic scan")] = 2000,
) -> None:
    """Submission latency, throughput and overhead over the CLI, both modes, one run."""
    args = argparse.Namespace(clients=clients, jobs_per_client=jobs_per_client, points=points)
    tmp = Path(tempfile.mkdtemp(prefix="c2r3d-bench-"))
    scan_path = write_scan(tmp / "scan.ply", n=args.points)
    scan = scan_path.read_bytes()
    in_process_job(scan_path)  # warm the imports of this process
    rows, overhead = {}, {}
    for mode, factory in (("embedded", embedded_stack), ("scale-out", scale_out_stack)):
        with factory(tmp / mode) as stack:
            single_job(stack, scan)  # warm the worker process (first task imports the registry)
            e2e, pipeline = single_job(stack, scan)
            overhead[mode] = {"service_e2e_s": e2e, "pipeline_s": pipeline}
            rows[mode] = load(stack, scan, args.clients, args.jobs_per_client)
    cli = cli_job(scan_path, tmp / "cli.glb")
    library = in_process_job(scan_path)
    result = {
        "machine": machine(),
        "args": vars(args),
        "load": rows,
        "overhead": overhead,
        "cli_s": cli,
        "library_s": library,
    }
    print(json.dumps(result, indent=2))
    write_docs(result)


def write_docs(r: dict) -> None:
    lines = [
        MARK_START,
        "",
        f"Machine: {r['machine']} (shared with other work while measured; expect noise). "
        f"Command: `python bench/service_load.py --clients {r['args']['clients']} --jobs-per-client "
        f"{r['args']['jobs_per_client']} --points {r['args']['points']}`; method `{METHOD}`, "
        "one worker process (concurrency 1).",
        "",
        "| mode | jobs | submit p50 (ms) | submit p95 (ms) | jobs/min | mean pipeline s/job |",
        "|---|---|---|---|---|---|",
    ]
    for mode, row in r["load"].items():
        lines.append(
            f"| {mode} | {row['succeeded']}/{row['submitted']} | {row['submit_p50_ms']:.0f} | "
            f"{row['submit_p95_ms']:.0f} | {row['jobs_per_min']:.1f} | {row['pipeline_mean_s']:.2f} |"
        )
    lines += [
        "",
        "One job on an idle, warm service (POST to downloaded mesh.glb) against the same job by the CLI "
        "(a fresh `c2r3d reconstruct` process) and by the library in a warm process:",
        "",
        "| mode | service e2e s | CLI s | library s | service / CLI | service / library |",
        "|---|---|---|---|---|---|",
    ]
    for mode, o in r["overhead"].items():
        lines.append(
            f"| {mode} | {o['service_e2e_s']:.2f} | {r['cli_s']:.2f} | {r['library_s']:.2f} | "
            f"{o['service_e2e_s'] / r['cli_s']:.2f} | {o['service_e2e_s'] / r['library_s']:.2f} |"
        )
    lines += ["", MARK_END]
    doc = ROOT / "docs" / "service.md"
    text = doc.read_text() if doc.exists() else ""
    if MARK_START in text and MARK_END in text:
        text = (
            text[: text.index(MARK_START)] + "\n".join(lines) + text[text.index(MARK_END) + len(MARK_END) :]
        )
    else:
        text += "\n" + "\n".join(lines) + "\n"
    doc.write_text(text)


if __name__ == "__main__":
    typer.run(main)
