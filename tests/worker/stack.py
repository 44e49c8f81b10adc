"""Real processes for integration tests and benchmarks: a uvicorn API and Celery workers on the
machine's Redis and PostgreSQL (scale-out mode), or ``c2r3d serve`` (embedded mode).

Every process runs in its own process group and is stopped (TERM, then KILL) on exit.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx
import redis

from tests.worker.helpers import (
    REDIS_HOST,
    REDIS_PORT,
    free_port,
    postgres_database,
    redis_test_db,
    stop_process,
    wait_for_port,
)

TERMINAL = ("succeeded", "failed", "cancelled")


class Stack:
    def __init__(self, base_url: str, env: dict[str, str], data_dir: Path, logs: Path):
        self.base_url, self.env, self.data_dir, self.logs = base_url, env, data_dir, logs
        self.workers: list[subprocess.Popen] = []
        self.processes: list[subprocess.Popen] = []

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.base_url, timeout=60, **kw)

    def start_worker(self, name: str | None = None) -> subprocess.Popen:
        name = name or f"w{len(self.workers)}"
        log = open(self.logs / f"worker-{name}.log", "ab")  # noqa: SIM115  (closed with the process)
        proc = subprocess.Popen(
            [sys.executable, "-m", "worker"],
            env=self.env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self.workers.append(proc)
        self.processes.append(proc)
        return proc

    def wait(
        self, job_id: str, statuses=TERMINAL, timeout: float = 120, client: httpx.Client | None = None
    ) -> dict:
        client = client or self.client()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            job = client.get(f"/jobs/{job_id}").json()
            if job["status"] in statuses:
                return job
            time.sleep(0.1)
        raise TimeoutError(f"job {job_id} still {job['status']} after {timeout} s; logs in {self.logs}")

    def log_tail(self, n: int = 4000) -> str:
        return "\n".join(
            f"== {p.name}\n{p.read_text(errors='replace')[-n:]}" for p in sorted(self.logs.glob("*.log"))
        )


def _env(data_dir: Path, **settings) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("C2R3D_")}
    env.update({f"C2R3D_{k.upper()}": str(v) for k, v in settings.items()})
    env["C2R3D_DATA_DIR"] = str(data_dir)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _delete_amqp_queues(url: str, names: list[str]) -> None:
    from kombu import Connection

    with contextlib.suppress(Exception), Connection(url, connect_timeout=5) as conn:
        channel = conn.channel()
        for name in names:
            channel.queue_delete(name)
            channel.exchange_delete(name)


@contextlib.contextmanager
def scale_out_stack(tmp: Path, *, workers: int = 1, **settings):
    """Uvicorn API + ``workers`` Celery worker processes on Redis (own db + queues) and a fresh PostgreSQL DB."""
    tag = uuid.uuid4().hex[:8]
    db_number = redis_test_db()
    queues = {"gpu_queue": f"c2r3d-test-gpu-{tag}", "cpu_queue": f"c2r3d-test-cpu-{tag}"}
    logs = tmp / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    with postgres_database() as db_url:
        broker = settings.pop("broker_url", f"redis://{REDIS_HOST}:{REDIS_PORT}/{db_number}")
        env = _env(tmp / "data", database_url=db_url, broker_url=broker, **queues, **settings)
        port = free_port()
        stack = Stack(f"http://127.0.0.1:{port}", env, tmp / "data", logs)
        try:
            api_log = open(logs / "api.log", "ab")  # noqa: SIM115  (closed with the process)
            api = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "uvicorn",
                    "--factory",
                    "service.app:create_app",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(port),
                    "--log-level",
                    "warning",
                ],
                env=env,
                stdout=api_log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            stack.processes.append(api)
            for _ in range(workers):
                stack.start_worker()
            wait_for_port(port, 90, api)
            yield stack
        finally:
            for proc in stack.processes:
                stop_process(proc)
            if broker.startswith("amqp"):
                _delete_amqp_queues(broker, list(queues.values()))
            with contextlib.suppress(redis.RedisError):
                r = redis.Redis(REDIS_HOST, REDIS_PORT, db=db_number)
                keys = [k for q in queues.values() for k in r.scan_iter(f"*{q}*")]
                if keys:
                    r.delete(*keys)


@contextlib.contextmanager
def embedded_stack(tmp: Path, **settings):
    """``c2r3d serve`` on a free loopback port with its own data directory."""
    logs = tmp / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    port = free_port()
    env = _env(tmp / "data", **settings)
    stack = Stack(f"http://127.0.0.1:{port}", env, tmp / "data", logs)
    log = open(logs / "serve.log", "ab")  # noqa: SIM115  (closed with the process)
    c2r3d = Path(sys.executable).with_name("c2r3d")
    proc = subprocess.Popen(
        [str(c2r3d), "serve", "--port", str(port), "--data-dir", str(tmp / "data")],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    stack.processes.append(proc)
    try:
        wait_for_port(port, 120, proc)
        yield stack
    finally:
        stop_process(proc, timeout=30)
