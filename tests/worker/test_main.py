"""The whole flow against real processes: uvicorn API, Celery worker processes (``python -m worker``),
the machine's Redis and a fresh PostgreSQL database. Marked ``integration`` (and ``slow``).
"""

from __future__ import annotations

import http.server
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import trimesh

from tests.worker.helpers import trickling_receiver, write_scan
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
        webhook_timeout_seconds=30,
        max_upload_bytes=2 * 1024**2,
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
        health = subprocess.run(
            [sys.executable, "-m", "worker.health"], env=stack.env, capture_output=True, text=True, timeout=60
        )
        assert health.returncode == 0 and "answers" in health.stdout, health.stdout + health.stderr
        pool = subprocess.run(
            [sys.executable, "-m", "worker.health", "webhooks"],
            env=stack.env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert pool.returncode == 0 and "webhooks@" in pool.stdout, pool.stdout + pool.stderr
        headers, body = receiver.received[0]
        assert webhooks.verify(
            SECRET, headers[webhooks.TIMESTAMP_HEADER], body, headers[webhooks.SIGNATURE_HEADER]
        )
        assert json.loads(body)["job"]["id"] == job["id"] and json.loads(body)["event"] == "job.succeeded"
    finally:
        receiver.close()


def test_a_receiver_trickling_its_answer_never_delays_the_next_job(stack, tmp_path):
    scan = sample_scan(tmp_path).read_bytes()
    with trickling_receiver(interval=1.0) as receiver, stack.client() as c:
        first = c.post(
            "/reconstruct",
            files={"file": (SAMPLE.name, scan)},
            data={"method": "ball-pivoting", "callback_url": receiver.url},
        )
        assert first.status_code == 202, first.text
        assert stack.wait(first.json()["id"], timeout=180, client=c)["status"] == "succeeded"
        deadline = time.monotonic() + 30
        while not receiver.connections and time.monotonic() < deadline:
            time.sleep(0.1)
        assert receiver.connections, "the webhook was never delivered"
        t0 = time.monotonic()
        second = c.post("/reconstruct", files={"file": (SAMPLE.name, scan)}, data={"method": "ball-pivoting"})
        assert second.status_code == 202, second.text
        job = stack.wait(second.json()["id"], timeout=180, client=c)
        elapsed = time.monotonic() - t0
    assert job["status"] == "succeeded", (job, stack.log_tail())
    # the delivery in flight holds its 30 s deadline in the webhook pool, not the one reconstruction slot
    assert elapsed < 20, (elapsed, stack.log_tail())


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


def raw_chunked_upload(base_url: str, limit_chunks: int, chunk: bytes, headers: dict) -> tuple[int, dict]:
    """Send a chunked multipart body over a raw socket, stop after ``limit_chunks`` chunks without
    finishing it, and read the answer: a 413 here was sent before the body was complete.
    """
    import socket
    from urllib.parse import urlsplit

    url = urlsplit(base_url)
    sock = socket.create_connection((url.hostname, url.port), timeout=30)
    try:
        head = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
        sock.sendall(
            (
                f"POST /reconstruct HTTP/1.1\r\nHost: {url.netloc}\r\nTransfer-Encoding: chunked\r\n"
                f"Content-Type: multipart/form-data; boundary=B\r\n{head}\r\n"
            ).encode()
        )
        preamble = b'--B\r\nContent-Disposition: form-data; name="file"; filename="big.ply"\r\n\r\n'
        try:
            for piece in [preamble] + [chunk] * limit_chunks:
                sock.sendall(f"{len(piece):x}\r\n".encode() + piece + b"\r\n")
        except (BrokenPipeError, ConnectionResetError):  # the server answered and stopped reading
            pass
        response = b""
        while b"\r\n\r\n" not in response or not response.rstrip().endswith(b"}"):
            data = sock.recv(65536)
            if not data:
                break
            response += data
    finally:
        sock.close()
    status = int(response.split(b" ", 2)[1])
    return status, json.loads(
        response.split(b"\r\n\r\n", 1)[1].split(b"\r\n", 1)[-1]
        if b"chunked" in response.split(b"\r\n\r\n", 1)[0].lower()
        else response.split(b"\r\n\r\n", 1)[1]
    )


def test_error_paths_over_http_keys_tenants_idempotency_413_415_422(stack, tmp_path):
    """Runs last in this module: creating a key switches key-less loopback access off."""
    import subprocess
    import sys

    c2r3d = Path(sys.executable).with_name("c2r3d")
    keys = {
        t: subprocess.run(
            [str(c2r3d), "keys", "create", "--tenant", t],
            env=stack.env,
            capture_output=True,
            text=True,
            timeout=120,
            check=True,
        ).stdout.strip()
        for t in ("acme", "globex")
    }
    scan = write_scan(tmp_path / "e.ply", n=500).read_bytes()
    with stack.client() as anonymous:
        r = anonymous.get("/jobs")
        assert r.status_code == 401 and r.json()["error"]["code"] == "unauthorized"
    with (
        stack.client(headers={"X-API-Key": keys["acme"]}) as acme,
        stack.client(headers={"Authorization": f"Bearer {keys['globex']}"}) as globex,
    ):
        first = acme.post(
            "/reconstruct",
            files={"file": ("e.ply", scan)},
            data={"method": "ball-pivoting"},
            headers={"Idempotency-Key": "shift-7-scan-1"},
        )
        again = acme.post(
            "/reconstruct",
            files={"file": ("e.ply", scan)},
            data={"method": "ball-pivoting"},
            headers={"Idempotency-Key": "shift-7-scan-1"},
        )
        assert first.status_code == again.status_code == 202 and first.json()["id"] == again.json()["id"]
        other = acme.post(
            "/reconstruct",
            files={"file": ("e.ply", scan)},
            data={"method": "poisson"},
            headers={"Idempotency-Key": "shift-7-scan-1"},
        )
        assert other.status_code == 409 and other.json()["error"]["code"] == "idempotency_conflict"
        job_id = first.json()["id"]
        for method, path in [
            ("GET", f"/jobs/{job_id}"),
            ("POST", f"/jobs/{job_id}/cancel"),
            ("GET", f"/jobs/{job_id}/artifacts/mesh.glb"),
            ("DELETE", f"/jobs/{job_id}"),
        ]:
            r = globex.request(method, path)
            assert r.status_code == 404 and r.json()["error"]["code"] == "job_not_found", (method, path)
        r = acme.post("/reconstruct", files={"file": ("x.bin", b"\x00\x13\x37garbage" * 100)})
        assert r.status_code == 415 and set(r.json()["error"]) == {"code", "message", "details"}
        r = acme.post("/reconstruct", files={"file": ("e.ply", scan)}, data={"resolution": "100000"})
        assert r.status_code == 422 and r.json()["error"]["code"] == "validation_error"
        assert stack.wait(job_id, client=acme, timeout=180)["status"] == "succeeded"
    # 2 MiB limit (stack settings): 34 chunks of 64 KiB = 2.1 MiB sent, the body never finished
    status, body = raw_chunked_upload(stack.base_url, 34, b"z" * 65536, {"X-API-Key": keys["acme"]})
    assert status == 413 and body["error"]["code"] == "upload_too_large"


@pytest.fixture
def rabbit_stack(tmp_path):
    with scale_out_stack(tmp_path, broker_url="amqp://guest:guest@127.0.0.1:5672//") as s:
        yield s


def test_rabbitmq_broker_runs_a_job(rabbit_stack, tmp_path):
    scan = write_scan(tmp_path / "r.ply", n=1500).read_bytes()
    with rabbit_stack.client() as c:
        job = c.post("/reconstruct", files={"file": ("r.ply", scan)}, data={"method": "ball-pivoting"}).json()
        done = rabbit_stack.wait(job["id"], timeout=180, client=c)
    assert done["status"] == "succeeded", (done["error"], rabbit_stack.log_tail())
