"""API restarts during uploads (issue table row 3): slow uploads in flight while the API process is
SIGKILLed or SIGTERMed; each client then retries with the same Idempotency-Key on a new API.

Promised: exactly one job per key, whose stored input is the client's exact bytes; a retry returns
the job the interrupted request created (if it got that far); no staging file is left behind
(``service.app.sweep_staging`` at start-up, age limit lowered to 1 s here).
"""

from __future__ import annotations

import signal
import threading
import time
import uuid

import httpx
import pytest

from tests.reliability.harness import chaos_stack, restart_api, scan_bytes, slow_multipart, submit

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(300)]

UPLOADS = 3


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_api_restart_during_uploads_gives_one_job_per_key_and_no_leftovers(tmp_path, sig):
    with chaos_stack(tmp_path, workers=1, task_seconds=0.2, staging_max_age_seconds=1) as stack:
        try:
            run(stack, sig)
        except BaseException:
            print(stack.log_tail())
            raise


def run(stack, sig) -> None:
    scans = [scan_bytes(400, seed=i) for i in range(UPLOADS)]
    keys = [uuid.uuid4().hex for _ in range(UPLOADS)]
    first: dict[int, object] = {}

    def slow_upload(i: int) -> None:
        headers, chunks = slow_multipart(scans[i], chunk=256, pause_s=0.05)  # ~1.2 s per 6 kB body
        try:
            with httpx.Client(base_url=stack.base_url, timeout=60) as c:
                first[i] = c.post(
                    "/reconstruct", content=chunks(), headers={**headers, "Idempotency-Key": keys[i]}
                )
        except httpx.HTTPError as exc:
            first[i] = exc

    threads = [threading.Thread(target=slow_upload, args=(i,), daemon=True) for i in range(UPLOADS)]
    for t in threads:
        t.start()
    time.sleep(0.6)  # the bodies are half sent
    api = stack.processes[0]
    api.send_signal(sig)
    api.wait(timeout=60)
    for t in threads:
        t.join(timeout=60)
    time.sleep(1.2)  # the killed API's staging files are now older than the 1 s age limit
    restart_api(stack)

    with stack.client() as c:
        ids = []
        for i in range(UPLOADS):
            again = [submit(c, scans[i], key=keys[i]) for _ in range(2)]
            assert [r.status_code for r in again] == [202, 202], [r.text for r in again]
            assert again[0].json()["id"] == again[1].json()["id"]
            if isinstance(first[i], httpx.Response) and first[i].status_code == 202:
                assert first[i].json()["id"] == again[0].json()["id"]
            ids.append(again[0].json()["id"])
        listed = c.get("/jobs", params={"limit": 50}).json()
        assert sorted(j["id"] for j in listed["data"]) == sorted(ids)  # exactly one job per key
        for i, job_id in enumerate(ids):
            stored = stack.data_dir / "artifacts" / "inputs" / job_id / "scan.ply"
            assert stored.read_bytes() == scans[i]  # the whole input, byte for byte
            assert stack.wait(job_id, timeout=120, client=c)["status"] == "succeeded"
    incoming = stack.data_dir / "incoming"
    assert not incoming.exists() or sorted(p.name for p in incoming.iterdir()) == []
    print(sig.name, {i: getattr(r, "status_code", type(r).__name__) for i, r in first.items()})
