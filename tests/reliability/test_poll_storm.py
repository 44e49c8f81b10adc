"""Poll storms (issue table row 11): one tenant polling ``GET /jobs/{id}`` from many threads against a
real uvicorn gets 429 with Retry-After past its read bucket, while another tenant polling at the same
time keeps getting fast 200s; the stormer is served again after the Retry-After.
"""

from __future__ import annotations

import statistics
import threading
import time

import pytest

from tests.reliability.harness import scan_bytes, submit, tenant_keys
from tests.worker.stack import scale_out_stack

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

POLL_RATE, POLL_BURST = 5.0, 20
STORM_THREADS, STORM_SECONDS = 8, 4.0


def test_a_poll_storm_gets_429_while_another_tenant_stays_fast(tmp_path):
    with scale_out_stack(
        tmp_path, workers=0, poll_rate_per_second=POLL_RATE, poll_burst=POLL_BURST, rate_limit_per_minute=1000
    ) as stack:
        alpha_key, beta_key = tenant_keys(stack, "alpha", "beta")
        alpha = stack.client(headers={"X-API-Key": alpha_key})
        beta = stack.client(headers={"X-API-Key": beta_key})
        scan = scan_bytes(400)
        alpha_job = submit(alpha, scan).json()["id"]  # submissions are not reads: the bucket is full
        beta_job = submit(beta, scan).json()["id"]

        storm: list[tuple[int, str | None, str | None]] = []
        calm: list[tuple[int, float]] = []
        lock = threading.Lock()
        stop = time.monotonic() + STORM_SECONDS

        def stormer():
            with stack.client(headers={"X-API-Key": alpha_key}) as c:
                while time.monotonic() < stop:
                    r = c.get(f"/jobs/{alpha_job}")
                    code = r.json()["error"]["code"] if r.status_code != 200 else None
                    with lock:
                        storm.append((r.status_code, r.headers.get("retry-after"), code))

        def polite():  # 2 polls a second, well inside its own bucket
            while time.monotonic() < stop:
                t0 = time.monotonic()
                r = beta.get(f"/jobs/{beta_job}")
                calm.append((r.status_code, time.monotonic() - t0))
                time.sleep(0.5)

        threads = [threading.Thread(target=stormer) for _ in range(STORM_THREADS)]
        threads.append(threading.Thread(target=polite))
        started = time.monotonic()
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=60)
        elapsed = time.monotonic() - started

        statuses = [s for s, _, _ in storm]
        admitted = statuses.count(200)
        limited = [(retry, code) for s, retry, code in storm if s == 429]
        assert set(statuses) <= {200, 429}, sorted(set(statuses))
        # one API process, one bucket: at most the burst plus what refilled during the storm
        assert POLL_BURST <= admitted <= POLL_BURST + POLL_RATE * elapsed + 2, (admitted, elapsed)
        assert len(limited) >= 2 * admitted, (len(limited), admitted)
        assert all(code == "rate_limited" and retry and int(retry) >= 1 for retry, code in limited)

        assert calm and all(s == 200 for s, _ in calm), calm  # the other tenant is not limited
        latencies = sorted(t for _, t in calm)
        assert max(latencies) < 2.0, latencies  # admitted polls stay fast under the storm (loaded 2-core box)

        time.sleep(int(limited[-1][0]) + 0.1)  # after the Retry-After the stormer is served again
        assert alpha.get(f"/jobs/{alpha_job}").status_code == 200
        print(
            f"\npoll storm: {len(storm)} polls from {STORM_THREADS} threads in {elapsed:.1f} s: "
            f"{admitted} x 200, {len(limited)} x 429; other tenant {len(calm)} x 200, "
            f"p50 {statistics.median(latencies) * 1000:.0f} ms, max {max(latencies) * 1000:.0f} ms"
        )
