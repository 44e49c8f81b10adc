"""Chaos benchmark, the long versions of tests/reliability: worker kills and broker restarts under load.

    nice -n 10 python bench/chaos.py [--jobs 300] [--clients 20] [--kills 10] [--broker-jobs 120]

Phase ``kills``: an API and 2 stand-in workers (``tests.reliability.standin_worker``, a 0.3 s task
in place of the networks) on the machine's Redis and a fresh PostgreSQL database; ``--clients``
threads submit ``--jobs`` jobs while a killer signals a busy worker every ``--kill-every`` seconds,
cycling SIGKILL of a pool child, SIGKILL of the process group, SIGTERM and SIGQUIT (each but the
first followed by a replacement worker). Phase ``broker``: the same stack on a private
``redis-server`` (no persistence) that is SIGKILLed, restarted, SIGTERMed and restarted while
jobs are submitted. Then every accepted job is audited (tests/reliability/harness.py: ``audit``).

Phase ``abuse`` (the long versions of the row-11 tests, on an API with the default limits): one
tenant polls from ``--poll-threads`` threads for ``--poll-seconds`` while another polls twice a
second (answers and the calm tenant's latency, against the same calm polling without the storm);
then ``--slow-clients`` raw-socket clients trickle bodies at once (the first stalls, the others send
a byte every second) and the time to each one's 408 and the API's ``/healthz`` latency meanwhile are
measured.

Writes bench/results/reliability_chaos.json, docs/figures/reliability_kills.png,
docs/figures/reliability_broker.png and the tables between the ``bench:reliability`` markers of
docs/reliability.md.
"""

from __future__ import annotations

import json
import signal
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

from bench.service_load import machine, percentile  # noqa: E402
from tests.reliability.harness import (  # noqa: E402
    KILL_KINDS,
    ChaosReport,
    PrivateRedis,
    RawRequest,
    chaos_stack,
    multipart_head,
    run_chaos,
    scan_bytes,
    submit,
    tenant_keys,
)
from tests.worker.stack import scale_out_stack  # noqa: E402

RESULTS = ROOT / "bench" / "results" / "reliability_chaos.json"
FIGURES = ROOT / "docs" / "figures"
DOC = ROOT / "docs" / "reliability.md"
MARK_START, MARK_END = "<!-- bench:reliability -->", "<!-- /bench:reliability -->"
TASK_SECONDS = 0.3


def kills_phase(jobs: int, clients: int, kills: int, kill_every: float, settle_timeout: float) -> ChaosReport:
    plan = [KILL_KINDS[i % len(KILL_KINDS)] for i in range(kills)]
    with (
        tempfile.TemporaryDirectory() as tmp,
        chaos_stack(Path(tmp), workers=2, task_seconds=TASK_SECONDS) as s,
    ):
        try:
            return run_chaos(
                s,
                jobs=jobs,
                clients=clients,
                kills=plan,
                kill_every_s=kill_every,
                settle_timeout_s=settle_timeout,
            )
        except BaseException:
            print(s.log_tail())
            raise


def broker_phase(jobs: int, clients: int, settle_timeout: float) -> ChaosReport:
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
                        settle_timeout_s=settle_timeout,
                        disrupt=restarts,
                    )
                except BaseException:
                    print(s.log_tail())
                    raise
        finally:
            broker.stop()


ABUSE_BODY_IDLE_S = 5.0
"""``body_idle_timeout_seconds`` of the abuse phase (default 30 s; shorter keeps the run short, the
minimum rate stays the default 1024 B/s)"""


def _calm_polls(client, job_id: str, until: float) -> list[float]:
    """Latencies of polls twice a second until ``until`` (all must be 200)."""
    out = []
    while time.monotonic() < until:
        t0 = time.monotonic()
        r = client.get(f"/jobs/{job_id}")
        if r.status_code != 200:
            raise RuntimeError(f"calm tenant answered {r.status_code}: {r.text[:200]}")
        out.append(time.monotonic() - t0)
        time.sleep(0.5)
    return out


def abuse_phase(poll_threads: int, poll_seconds: float, slow_clients: int) -> dict:
    """Poll storm and slowloris against one API with the default poll and body limits."""
    from worker.settings import Settings

    defaults = Settings()
    with (
        tempfile.TemporaryDirectory() as tmp,
        scale_out_stack(Path(tmp), workers=0, body_idle_timeout_seconds=ABUSE_BODY_IDLE_S) as s,
    ):
        storm_key, calm_key = tenant_keys(s, "storm", "calm")
        storm_client = s.client(headers={"X-API-Key": storm_key})
        calm_client = s.client(headers={"X-API-Key": calm_key})
        scan = scan_bytes(400)
        storm_job = submit(storm_client, scan).json()["id"]
        calm_job = submit(calm_client, scan).json()["id"]
        baseline = _calm_polls(calm_client, calm_job, time.monotonic() + poll_seconds)

        answers: dict[int, int] = {}
        lock = threading.Lock()
        stop = time.monotonic() + poll_seconds

        def stormer() -> None:
            with s.client(headers={"X-API-Key": storm_key}) as c:
                while time.monotonic() < stop:
                    code = c.get(f"/jobs/{storm_job}").status_code
                    with lock:
                        answers[code] = answers.get(code, 0) + 1

        threads = [threading.Thread(target=stormer) for _ in range(poll_threads)]
        started = time.monotonic()
        for t in threads:
            t.start()
        during = _calm_polls(calm_client, calm_job, stop)
        for t in threads:
            t.join()
        storm_s = time.monotonic() - started

        # slowloris: every client opens a body; the first then stalls, the others trickle 1 byte/s
        reqs = [
            RawRequest(
                s.base_url,
                "POST",
                "/reconstruct",
                {
                    "Content-Type": "multipart/form-data; boundary=B",
                    "Content-Length": "1000000",
                    "X-API-Key": storm_key,  # a keyless body is answered 401 before it is read
                },
            )
            for _ in range(slow_clients)
        ]
        cut_after: list[float | None] = [None] * slow_clients
        t0 = time.monotonic()
        for req in reqs:
            req.send(multipart_head())
        health = []
        while any(c is None for c in cut_after) and time.monotonic() - t0 < 10 * ABUSE_BODY_IDLE_S:
            round_end = time.monotonic() + 1.0
            for i, req in enumerate(reqs):
                if cut_after[i] is None and i > 0:
                    req.send(b"x")
            h0 = time.monotonic()
            s.client().get("/healthz").raise_for_status()
            health.append(time.monotonic() - h0)
            while time.monotonic() < round_end:  # watch for answers to within ~20 ms until the next byte
                for i, req in enumerate(reqs):
                    if cut_after[i] is None and req.answered(0.02 / len(reqs)):
                        status, _, _ = req.response()
                        cut_after[i] = round(time.monotonic() - t0, 2) if status == 408 else -status
        closed = sum(req.closed_by_server(5) for req in reqs)
        for req in reqs:
            req.close()
        incoming = Path(s.data_dir) / "incoming"
        leftovers = len(list(incoming.iterdir())) if incoming.is_dir() else 0

    cut = [c for c in cut_after if c is not None and c >= 0]
    return {
        "poll_rate_per_second": defaults.poll_rate_per_second,
        "poll_burst": defaults.poll_burst,
        "poll_threads": poll_threads,
        "storm_s": round(storm_s, 1),
        "storm_answers": {str(k): v for k, v in sorted(answers.items())},
        "storm_admitted_per_s": round(answers.get(200, 0) / storm_s, 1),
        "calm_p50_ms_without_storm": round(1000 * statistics.median(baseline), 1),
        "calm_p95_ms_without_storm": round(1000 * percentile(baseline, 0.95), 1),
        "calm_p50_ms_during_storm": round(1000 * statistics.median(during), 1),
        "calm_p95_ms_during_storm": round(1000 * percentile(during, 0.95), 1),
        "body_idle_timeout_s": ABUSE_BODY_IDLE_S,
        "body_min_bytes_per_second": defaults.body_min_bytes_per_second,
        "slow_clients": slow_clients,
        "slow_cut_408": len(cut),
        "slow_not_cut": sum(c is None for c in cut_after),
        "slow_other_status": [-c for c in cut_after if c is not None and c < 0],
        "stalled_cut_after_s": cut_after[0],
        "trickling_cut_after_s": [min(cut[1:], default=None), max(cut[1:], default=None)],
        "slow_connections_closed": closed,
        "slow_staging_leftovers": leftovers,
        "healthz_p50_ms_during_slowloris": round(1000 * statistics.median(health), 1) if health else None,
        "healthz_max_ms_during_slowloris": round(1000 * max(health), 1) if health else None,
    }


def abuse_table(a: dict) -> str:
    answers = ", ".join(f"{n} x {code}" for code, n in a["storm_answers"].items())
    trickle = a["trickling_cut_after_s"]
    return "\n".join(
        [
            "| abuse | load | answers | the others meanwhile |",
            "|---|---|---|---|",
            f"| poll storm (limit {a['poll_rate_per_second']:g}/s, burst {a['poll_burst']}) | "
            f"{a['poll_threads']} threads of one tenant for {a['storm_s']} s | {answers} "
            f"({a['storm_admitted_per_s']} admitted/s) | other tenant polling 2/s: all 200, p50 / p95 "
            f"{a['calm_p50_ms_during_storm']} / {a['calm_p95_ms_during_storm']} ms (without the storm "
            f"{a['calm_p50_ms_without_storm']} / {a['calm_p95_ms_without_storm']} ms) |",
            f"| slowloris (idle {a['body_idle_timeout_s']:g} s, floor {a['body_min_bytes_per_second']:g} B/s) | "
            f"{a['slow_clients']} bodies at once: 1 stalled, {a['slow_clients'] - 1} trickling 1 B/s | "
            f"{a['slow_cut_408']} x 408 (stalled after {a['stalled_cut_after_s']} s, trickling after "
            f"{trickle[0]}-{trickle[1]} s), {a['slow_not_cut']} not cut, {a['slow_connections_closed']} "
            f"connections closed by the server, {a['slow_staging_leftovers']} staging files left | "
            f"`/healthz` p50 {a['healthz_p50_ms_during_slowloris']} ms, max "
            f"{a['healthz_max_ms_during_slowloris']} ms |",
        ]
    )


def commit() -> str:
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    return out.stdout.strip() or "?"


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


def table(kills: dict, broker: dict, command: str, measured_at: str) -> str:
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
            f"Machine: {machine()} (shared with a training run and other engineers' work while measured), "
            f"commit {measured_at}. Command: `{command}`; stand-in task {TASK_SECONDS} s; lease 3 s, reaper every 1 s, "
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
    poll_threads: Annotated[int, typer.Option(help="threads of the polling tenant in the abuse phase")] = 16,
    poll_seconds: Annotated[float, typer.Option(help="seconds of the poll storm")] = 10.0,
    slow_clients: Annotated[int, typer.Option(help="slowloris clients at once in the abuse phase")] = 20,
    settle_timeout: Annotated[
        float,
        typer.Option(
            help="seconds after the last submission and disruption before unsettled jobs count as lost"
        ),
    ] = 600.0,
    write: Annotated[bool, typer.Option(help="write results, figures and docs")] = True,
) -> None:
    command = " ".join(["python bench/chaos.py", *sys.argv[1:]])
    measured_at = commit()  # the code under test is the one loaded now, whatever is committed meanwhile
    started = time.monotonic()
    k = kills_phase(jobs, clients, kills, kill_every, settle_timeout)
    print(json.dumps(summary(k), indent=1))
    b = broker_phase(broker_jobs, clients, settle_timeout)
    print(json.dumps(summary(b), indent=1))
    a = abuse_phase(poll_threads, poll_seconds, slow_clients)
    print(json.dumps(a, indent=1))
    results = {
        "machine": machine(),
        "commit": measured_at,
        "command": command,
        "wall_s": round(time.monotonic() - started, 1),
        "kills": summary(k),
        "broker": summary(b),
        "abuse": a,
    }
    tables = table(results["kills"], results["broker"], command, measured_at) + "\n\n" + abuse_table(a)
    print(tables)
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
        write_doc(tables)


if __name__ == "__main__":
    typer.run(main)
