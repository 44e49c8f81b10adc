"""Broker restarts under load (issue table row 2): a private ``redis-server`` with no persistence,
killed with SIGKILL and restarted, then stopped with SIGTERM and restarted, while jobs are submitted.
"""

from __future__ import annotations

import signal
import time

import pytest

from tests.reliability.harness import PrivateRedis, chaos_stack, scan_bytes, submit

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(300)]


def test_broker_restarts_lose_no_job_and_submit_never_answers_5xx(tmp_path):
    (tmp_path / "redis").mkdir()
    broker = PrivateRedis(tmp_path / "redis")
    broker.start()
    try:
        with chaos_stack(tmp_path / "stack", workers=1, task_seconds=0.3, broker_url=broker.url) as stack:
            try:
                run_phases(stack, broker)
            except BaseException:
                print(stack.log_tail())
                raise
    finally:
        broker.stop()


def run_phases(stack, broker: PrivateRedis) -> None:
    scan = scan_bytes(400)
    ids, statuses, down_latency = [], [], []
    with stack.client() as c:

        def submit_some(n: int, latencies: list | None = None) -> None:
            for _ in range(n):
                t0 = time.monotonic()
                r = submit(c, scan)
                if latencies is not None:
                    latencies.append(time.monotonic() - t0)
                statuses.append(r.status_code)
                if r.status_code == 202:
                    ids.append(r.json()["id"])

        submit_some(4)
        broker.kill(signal.SIGKILL)
        ready = c.get("/readyz")
        assert ready.status_code == 503 and "broker" in ready.json()["error"]["details"]["checks"], ready.text
        submit_some(
            3, down_latency
        )  # accepted while the broker is down: the row is durable, the reaper re-sends
        broker.start()
        submit_some(3)
        broker.kill(signal.SIGTERM)
        broker.start()
        submit_some(3)
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline:
            jobs = [c.get(f"/jobs/{i}").json() for i in ids]
            if all(j["status"] in ("succeeded", "failed", "cancelled") for j in jobs):
                break
            time.sleep(1)
        assert statuses == [202] * 13, statuses
        assert [j["status"] for j in jobs] == ["succeeded"] * 13, [(j["id"], j["status"]) for j in jobs]
        assert max(down_latency) < 15, down_latency
        assert c.get("/readyz").json().get("status") == "ready"
    print(f"submit while the broker was down: max {max(down_latency):.2f} s")
