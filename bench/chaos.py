"""Chaos benchmark, the long versions of tests/reliability: worker kills and broker restarts under load.

    nice -n 10 python bench/chaos.py [--jobs 300] [--clients 20] [--kills 10] [--broker-jobs 120]

Phase ``kills``: an API and 2 stand-in workers (``tests.reliability.standin_worker``, a 0.3 s task
in place of the networks) on the machine's Redis and a fresh PostgreSQL database; ``--clients``
threads submit ``--jobs`` jobs while a killer signals a busy worker every ``--kill-every`` seconds,
cycling SIGKILL of a pool child, SIGKILL of the process group, SIGTERM and SIGQUIT (each but the
first followed by a replacement worker). Phase ``broker``: the same stack on a private
``redis-server`` (no persistence) that is SIGKILLed, restarted, SIGTERMed and restarted while
jobs are submitted. Then every accepted job is audited (tests/reliability/harness.py: ``audit``).

Writes bench/results/reliability_chaos.json, docs/figures/reliability_kills.png,
docs/figures/reliability_broker.png and the table between the ``bench:reliability`` markers of
docs/reliability.md.
"""

from __future__ import annotations

import json
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Annotated

import typer

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.service_load import machine, percentile  # noqa: E402
from tests.reliability.harness import (  # noqa: E402
    KILL_KINDS,
    ChaosReport,
    PrivateRedis,
    chaos_stack,
    run_chaos,
)

RESULTS = ROOT / "bench" / "results" / "reliability_chaos.json"
FIGURES = ROOT / "docs" / "figures"
DOC = ROOT / "docs" / "reliability.md"
MARK_START, MARK_END = "<!-- bench:reliability -->", "<!-- /bench:reliability -->"
TASK_SECONDS = 0.3


def kills_phase(jobs: int, clients: int, kills: int, kill_every: float) -> ChaosReport:
    plan = [KILL_KINDS[i % len(KILL_KINDS)] for i in range(kills)]
    with (
        tempfile.TemporaryDirectory() as tmp,
        chaos_stack(Path(tmp), workers=2, task_seconds=TASK_SECONDS) as s,
    ):
        try:
            return run_chaos(
                s, jobs=jobs, clients=clients, kills=plan, kill_every_s=kill_every, settle_timeout_s=300
            )
        except BaseException:
            print(s.log_tail())
            raise


def broker_phase(jobs: int, clients: int) -> ChaosReport:
    """Submit ``jobs`` while the broker is SIGKILLed (down 5 s), restarted, SIGTERMed and restarted."""
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "redis").mkdir()
        broker = PrivateRedis(Path(tmp) / "redis")
        broker.start()

        def restarts(record) -> None:
            for sig, name, down_s in ((signal.SIGKILL, "SIGKILL", 5.0), (signal.SIGTERM, "SIGTERM", 2.0)):
                time.sleep(12)
                broker.kill(sig)
                record(f"broker {name}")
                time.sleep(down_s)
                broker.start()
                record("broker up")

        try:
            with chaos_stack(
                Path(tmp) / "stack", workers=2, task_seconds=TASK_SECONDS, broker_url=broker.url
            ) as s:
                try:
                    return run_chaos(
                        s,
                        jobs=jobs,
                        clients=clients,
                        kills=[],
                        kill_every_s=0,
                        settle_timeout_s=300,
                        disrupt=restarts,
                    )
                except BaseException:
                    print(s.log_tail())
                    raise
        finally:
            broker.stop()


def plot(report: ChaosReport, path: Path, title: str, events: list[tuple[float, str]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [p[0] for p in report.timeline]
    fig, (ax, hist) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [3, 1]})
    ax.plot(t, [p[1] for p in report.timeline], label="terminal", color="tab:green")
    ax.plot(t, [p[2] for p in report.timeline], label="running", color="tab:orange")
    ax.plot(t, [p[3] for p in report.timeline], label="queued", color="tab:blue")
    colours = {
        "sigkill_child": "tab:red",
        "sigkill_group": "black",
        "sigterm": "tab:purple",
        "sigquit": "tab:brown",
    }
    seen = set()
    for when, kind in events:
        colour = colours.get(
            kind, "tab:red" if "KILL" in kind else "tab:purple" if "TERM" in kind else "tab:gray"
        )
        ax.axvline(when, color=colour, lw=1, ls="--", label=None if kind in seen else kind)
        seen.add(kind)
    if report.settled_s is not None:
        ax.axvline(report.settled_s, color="tab:green", lw=1.5, label="all settled")
    ax.set_xlabel("seconds since the first submission")
    ax.set_ylabel("jobs")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="center right")
    lat = sorted(report.submit_latency_s)
    hist.hist(lat, bins=30, color="tab:gray")
    hist.set_xlabel("submit latency (s)")
    hist.set_title(f"p50 {percentile(lat, 0.5):.2f} s, p95 {percentile(lat, 0.95):.2f} s")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary(report: ChaosReport) -> dict:
    lat = report.submit_latency_s or [0.0]
    return {
        k: v
        for k, v in report.as_dict().items()
        if k not in ("timeline", "submit_latency_s", "submit_errors")
    } | {
        "submit_p50_s": round(percentile(lat, 0.5), 3),
        "submit_p95_s": round(percentile(lat, 0.95), 3),
        "submit_mean_s": round(statistics.mean(lat), 3),
        "submit_errors_sample": report.submit_errors[:5],
    }


def table(kills: dict, broker: dict, command: str) -> str:
    def row(name: str, r: dict, disruptions: str) -> str:
        settle = r["settle_after_last_kill_s"]
        return (
            f"| {name} | {r['jobs']} / {r['clients']} / {r['workers']} | {disruptions} | {r['accepted']} | "
            f"{r['submit_5xx']} | {r['lost']} | {r['duplicate_sets']} | {r['orphan_attempt_dirs']} | "
            f"{r['stuck_running']} | {json.dumps(r['statuses'])} | {json.dumps(r['attempts'])} | "
            f"{settle if settle is not None else 'not settled'} | {r['submit_p50_s']} / {r['submit_p95_s']} |"
        )

    kinds = ", ".join(f"{n}x {k}" for k, n in sorted(_count(k for _, k in kills["kills"]).items()))
    return "\n".join(
        [
            f"Machine: {machine()} (shared with a training run and other engineers' work while measured). "
            f"Command: `{command}`; stand-in task {TASK_SECONDS} s; lease 3 s, reaper every 1 s, "
            "lost-message re-send after 15 s, 3 attempts.",
            "",
            "| phase | jobs / clients / workers | disruptions | accepted | submit 5xx | lost | duplicate sets "
            "| orphan attempt dirs | stuck running | statuses | attempts -> jobs | settled s after last disruption "
            "| submit p50 / p95 s |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            row("worker kills", kills, kinds),
            row("broker restarts", broker, "broker SIGKILL (5 s down) + SIGTERM (2 s down)"),
        ]
    )


def _count(items) -> dict:
    out: dict = {}
    for item in items:
        out[item] = out.get(item, 0) + 1
    return out


def write_doc(text: str) -> None:
    doc = DOC.read_text()
    start, end = doc.index(MARK_START) + len(MARK_START), doc.index(MARK_END)
    DOC.write_text(doc[:start] + "\n\n" + text + "\n\n" + doc[end:])


def main(
    jobs: Annotated[int, typer.Option(help="jobs in the kill phase")] = 300,
    clients: Annotated[int, typer.Option(help="concurrent submitting clients")] = 20,
    kills: Annotated[int, typer.Option(help="worker kills, cycling the four kinds")] = 10,
    kill_every: Annotated[float, typer.Option(help="seconds between kills")] = 10.0,
    broker_jobs: Annotated[int, typer.Option(help="jobs in the broker phase")] = 120,
    write: Annotated[bool, typer.Option(help="write results, figures and docs")] = True,
) -> None:
    command = " ".join(["python bench/chaos.py", *sys.argv[1:]])
    started = time.monotonic()
    k = kills_phase(jobs, clients, kills, kill_every)
    print(json.dumps(summary(k), indent=1))
    b = broker_phase(broker_jobs, clients)
    print(json.dumps(summary(b), indent=1))
    results = {
        "machine": machine(),
        "command": command,
        "wall_s": round(time.monotonic() - started, 1),
        "kills": summary(k),
        "broker": summary(b),
    }
    print(table(results["kills"], results["broker"], command))
    if write:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(results, indent=1))
        plot(
            k,
            FIGURES / "reliability_kills.png",
            f"{jobs} jobs, {clients} clients, {kills} worker kills",
            k.kills,
        )
        plot(
            b, FIGURES / "reliability_broker.png", f"{broker_jobs} jobs, broker killed and restarted", b.kills
        )
        write_doc(table(results["kills"], results["broker"], command))


if __name__ == "__main__":
    typer.run(main)
