"""The whole flow against real processes: uvicorn API, Celery worker processes (``python -m worker``),
the machine's Redis and a fresh PostgreSQL database. Marked ``integration`` (and ``slow``)."""

from __future__ import annotations

import http.server
import io
import json
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest
import trimesh

from tests.worker.helpers import write_scan
from tests.worker.stack import scale_out_stack
from worker import webhooks

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(420)]

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "4096_obj_06.pcd"
SECRET = "integration-secret"


class Receiver:
    """A local webhook receiver on a free port, recording (headers, body)."""

    def __init__(self):
        received = self.received = []

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_POST(self):
                body = self.rfile.read(int(self.headers["Content-Length"]))
                received.append((dict(self.headers), body))
                self.send_response(200)
                self.end_headers()

            def log_message(self, *args):
                pass

        self.server = http.server.HTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_port}/hook"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("scaleout")
    with scale_out_stack(
        tmp,
        lease_seconds=4,
        reaper_interval_seconds=1,
        webhook_allow_private="true",
        webhook_secret=SECRET,
        webhook_backoff_seconds=0.5,
    ) as s:
        try:
            yield s
        except BaseException:
            print(s.log_tail())
            raise


def sample_scan(tmp_path: Path) -> Path:
    if SAMPLE.exists():
        return shutil.copy(SAMPLE, tmp_path / SAMPLE.name) and tmp_path / SAMPLE.name
    return write_scan(tmp_path / "scan.ply", n=4000)


def test_submit_sample_poll_to_succeeded_and_download_glb(stack, tmp_path):
    receiver = Receiver()
    try:
        with stack.client() as c, open(sample_scan(tmp_path), "rb") as fh:
            r = c.post(
                "/reconstruct",
                files={"file": (SAMPLE.name, fh)},
                data={
                    "method": "ball-pivoting",
                    "callback_url": receiver.url,
                    "metadata": json.dumps({"asset_id": "OBJ-06"}),
                },
            )
            assert r.status_code == 202, r.text
            job = stack.wait(r.json()["id"], timeout=180, client=c)
            assert job["status"] == "succeeded", (job, stack.log_tail())
            glb = c.get(job["links"]["mesh.glb"])
            mesh = trimesh.load(io.BytesIO(glb.content), file_type="glb", force="mesh")
            assert len(mesh.faces) > 1000
            metrics = c.get(job["links"]["metrics.json"]).json()
            assert metrics["job_id"] == job["id"] and "reconstruct" in metrics["timings"]
            listed = c.get("/jobs", params={"metadata": "asset_id:OBJ-06"}).json()
            assert [j["id"] for j in listed["data"]] == [job["id"]]
            deadline = time.monotonic() + 30
            while not receiver.received and time.monotonic() < deadline:
                time.sleep(0.1)
        headers, body = receiver.received[0]
        assert webhooks.verify(
            SECRET, headers[webhooks.TIMESTAMP_HEADER], body, headers[webhooks.SIGNATURE_HEADER]
        )
        assert json.loads(body)["job"]["id"] == job["id"] and json.loads(body)["event"] == "job.succeeded"
    finally:
        receiver.close()


def test_batch_of_several_scans_all_succeed(stack, tmp_path):
    files = [
        ("files", (f"s{i}.ply", write_scan(tmp_path / f"s{i}.ply", n=1500, seed=i).read_bytes()))
        for i in range(3)
    ]
    with stack.client() as c:
        r = c.post("/batches", files=files, data={"method": "ball-pivoting"})
        assert r.status_code == 202, r.text
        batch = r.json()
        for job in batch["jobs"]:
            assert stack.wait(job["id"], timeout=180, client=c)["status"] == "succeeded"
        final = c.get(f"/batches/{batch['id']}").json()
        assert final["counts"]["succeeded"] == 3 and final["total"] == 3


def test_cancel_running_and_queued_jobs_and_delete(stack, tmp_path):
    big = write_scan(tmp_path / "big.ply", n=40000).read_bytes()
    small = write_scan(tmp_path / "small.ply", n=500).read_bytes()
    with stack.client() as c:
        running = c.post("/reconstruct", files={"file": ("big.ply", big)}, data={"method": "poisson"}).json()
        queued = c.post(
            "/reconstruct", files={"file": ("small.ply", small)}, data={"method": "ball-pivoting"}
        ).json()
        stack.wait(running["id"], statuses=("running",), timeout=120, client=c)
        assert c.get(f"/jobs/{queued['id']}").json()["status"] == "queued"  # one worker, prefetch 1
        assert c.post(f"/jobs/{queued['id']}/cancel").json()["status"] == "cancelled"
        assert c.post(f"/jobs/{running['id']}/cancel").json()["cancel_requested"] is True
        done = stack.wait(running["id"], timeout=120, client=c)
        assert done["status"] == "cancelled" and done["artifacts"] == []
        assert c.delete(f"/jobs/{running['id']}").status_code == 204
        assert c.get(f"/jobs/{running['id']}").status_code == 404


def test_worker_killed_mid_job_is_recovered_by_lease_and_reaper(stack, tmp_path):
    scan = write_scan(tmp_path / "mid.ply", n=40000).read_bytes()
    with stack.client() as c:
        job = c.post("/reconstruct", files={"file": ("mid.ply", scan)}, data={"method": "poisson"}).json()
        stack.wait(job["id"], statuses=("running",), timeout=120, client=c)
        victim = stack.workers[0]
        os.killpg(victim.pid, signal.SIGKILL)  # the whole worker (main + pool child) dies
        victim.wait(timeout=10)
        stack.start_worker("replacement")
        done = stack.wait(job["id"], timeout=240, client=c)
        assert done["status"] == "succeeded", (done["error"], done["attempts"], stack.log_tail())
        assert done["attempts"] == 2
