"""Chaos harness shared by tests/reliability and ``bench/chaos.py``: a scale-out stack whose workers
run the stand-in task (``tests.reliability.standin_worker``), concurrent submitting clients, a
killer that signals worker processes, and an audit of the job store and the artifact tree.

Every process started here belongs to the stack (``tests.worker.stack``) and is stopped in its
``finally``; everything talks to 127.0.0.1 only.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import httpx

from tests.worker.helpers import stop_process, write_scan
from tests.worker.stack import TERMINAL, Stack, scale_out_stack

REPO_ROOT = Path(__file__).resolve().parents[2]

KILL_KINDS = ("sigkill_child", "sigkill_group", "sigterm", "sigquit")
"""how the killer stops a worker: SIGKILL of a pool child (Celery forks a new one), SIGKILL of the
whole process group (main, pool, heartbeats), SIGTERM (warm shutdown), SIGQUIT (cold shutdown)"""

#: settings of chaos stacks: short leases and a fast reaper so recovery is quick and measurable
CHAOS_SETTINGS = dict(
    lease_seconds=3,
    reaper_interval_seconds=1,
    requeue_queued_after_seconds=15,
    max_attempts=3,
    rate_limit_per_minute=100_000,
    poll_rate_per_second=100_000,
    poll_burst=100_000,
    max_active_jobs_per_tenant=100_000,
)


def start_standin_worker(
    stack: Stack, name: str | None = None, task_seconds: float = 0.5
) -> subprocess.Popen:
    """A ``tests.reliability.standin_worker`` process in its own process group, owned by ``stack``."""
    name = name or f"w{len(stack.workers)}"
    log = open(stack.logs / f"worker-{name}.log", "ab")  # noqa: SIM115  (closed with the process)
    env = {**stack.env, "CHAOS_TASK_SECONDS": str(task_seconds)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.reliability.standin_worker"],
        env=env,
        cwd=REPO_ROOT,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    stack.workers.append(proc)
    stack.processes.append(proc)
    return proc


@contextlib.contextmanager
def chaos_stack(tmp: Path, *, workers: int = 2, task_seconds: float = 0.5, **settings):
    """Uvicorn API + ``workers`` stand-in workers on the machine's Redis and a fresh PostgreSQL DB."""
    with scale_out_stack(tmp, workers=0, **{**CHAOS_SETTINGS, **settings}) as stack:
        stack.task_seconds = task_seconds
        for _ in range(workers):
            start_standin_worker(stack, task_seconds=task_seconds)
        yield stack


def scan_bytes(n: int = 400, seed: int = 0) -> bytes:
    """A binary PLY sphere of ``n`` points."""
    with tempfile.TemporaryDirectory() as tmp:
        return write_scan(Path(tmp) / "scan.ply", n=n, seed=seed).read_bytes()


SUBMIT_FIELDS = {"method": "poisson", "outputs": "glb,metrics"}
"""form fields of every chaos submission (the stand-in ignores the method; two outputs keep writes short)"""


def submit(
    client: httpx.Client, scan: bytes, *, key: str | None = None, name: str = "scan.ply"
) -> httpx.Response:
    headers = {"Idempotency-Key": key} if key else {}
    return client.post(
        "/reconstruct",
        files={"file": (name, scan)},
        data=SUBMIT_FIELDS,
        headers=headers,
    )


def pool_children(pid: int) -> list[int]:
    """Direct children of ``pid`` (Celery's pool processes of a worker's main process)."""
    out = []
    with contextlib.suppress(OSError):
        for task in os.listdir(f"/proc/{pid}/task"):
            with contextlib.suppress(OSError), open(f"/proc/{pid}/task/{task}/children") as fh:
                out += [int(p) for p in fh.read().split()]
    return out


def live_workers(stack: Stack) -> list[subprocess.Popen]:
    return [p for p in stack.workers if p.poll() is None]


def is_busy(proc: subprocess.Popen) -> bool:
    """A worker is running a job when a pool child has a child of its own (the lease heartbeat)."""
    return any(pool_children(child) for child in pool_children(proc.pid))


def pick_busy_worker(stack: Stack, rng: random.Random, wait_s: float) -> subprocess.Popen | None:
    """A live worker that is running a job (polled for up to ``wait_s``), else any live worker."""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        busy = [p for p in live_workers(stack) if is_busy(p)]
        if busy:
            return rng.choice(busy)
        time.sleep(0.05)
    live = live_workers(stack)
    return rng.choice(live) if live else None


def kill_worker(stack: Stack, proc: subprocess.Popen, kind: str, task_seconds: float) -> bool:
    """Signal one worker as ``kind`` says; returns True when a replacement worker was started."""
    if kind == "sigkill_child":
        children = pool_children(proc.pid)
        if children:
            os.kill(children[0], signal.SIGKILL)  # Celery's main process forks a new pool child
        return False
    if kind == "sigkill_group":
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    elif kind == "sigterm":
        proc.send_signal(signal.SIGTERM)
    elif kind == "sigquit":
        proc.send_signal(signal.SIGQUIT)
    else:
        raise ValueError(f"unknown kill kind {kind!r}; valid: {KILL_KINDS}")
    stack.workers.remove(proc)  # never picked again (a warm shutdown may take a while); still stopped at exit
    start_standin_worker(stack, task_seconds=task_seconds)  # the replacement starts at once
    threading.Thread(target=_reap, args=(proc,), daemon=True).start()
    return True


def _reap(proc: subprocess.Popen, grace_s: float = 60) -> None:
    """Let a signalled worker finish its shutdown on its own; end its group if it overstays."""
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=grace_s)
    stop_process(proc)


@dataclass
class ChaosReport:
    jobs: int
    clients: int
    workers: int
    task_seconds: float
    accepted: int = 0
    submit_5xx: int = 0
    submit_errors: list[str] = field(default_factory=list)
    kills: list[tuple[float, str]] = field(default_factory=list)
    """(seconds since start, kind)"""
    statuses: dict[str, int] = field(default_factory=dict)
    lost: int = 0
    """accepted jobs missing from the store or not terminal at the end"""
    stuck_running: int = 0
    published_sets: dict[str, int] = field(default_factory=dict)
    """published sets holding a full artifact set, per succeeded job -> count of such jobs"""
    duplicate_sets: int = 0
    """succeeded jobs with more than one full artifact set on disk"""
    orphan_attempt_dirs: int = 0
    """attempt folders left after the job ended, and published sets the row does not point at"""
    attempts: dict[int, int] = field(default_factory=dict)
    """attempts -> number of jobs"""
    error_codes: dict[str, int] = field(default_factory=dict)
    last_kill_s: float = 0.0
    last_submit_s: float = 0.0
    settled_s: float | None = None
    """seconds since start at which every accepted job was terminal"""
    settle_after_last_kill_s: float | None = None
    submit_latency_s: list[float] = field(default_factory=list)
    timeline: list[tuple[float, int, int, int]] = field(default_factory=list)
    """(seconds, terminal, running, queued) samples"""

    def as_dict(self) -> dict:
        return asdict(self)


def _counts(client: httpx.Client, stack: Stack) -> dict[str, int]:
    """Job counts by status from the Prometheus endpoint (cluster-wide, one request; the stack's
    metrics token when it has one, since tenant keys do not open it).
    """
    token = stack.env.get("C2R3D_METRICS_TOKEN")
    answer = client.get("/metrics", headers={"Authorization": f"Bearer {token}"} if token else {})
    answer.raise_for_status()
    counts = {}
    for line in answer.text.splitlines():
        if line.startswith("c2r3d_jobs{"):
            state = line.split('state="', 1)[1].split('"', 1)[0]
            counts[state] = int(float(line.rsplit(" ", 1)[1]))
    return counts


def run_chaos(
    stack: Stack,
    *,
    jobs: int,
    clients: int,
    kills: list[str],
    kill_every_s: float,
    settle_timeout_s: float,
    scan_points: int = 400,
    seed: int = 0,
    disrupt: Callable[[Callable[[str], None]], None] | None = None,
) -> ChaosReport:
    """Submit ``jobs`` from ``clients`` threads while a killer applies ``kills`` (one every
    ``kill_every_s``) and ``disrupt(record)`` runs, then wait until every accepted job is terminal
    and audit the result.
    """
    rng = random.Random(seed)
    task_seconds = stack.task_seconds
    report = ChaosReport(
        jobs=jobs, clients=clients, workers=len(live_workers(stack)), task_seconds=task_seconds
    )
    scans = [scan_bytes(scan_points, seed=i) for i in range(8)]
    ids: list[str] = []
    lock = threading.Lock()
    start = time.monotonic()
    per_client = [jobs // clients + (1 if i < jobs % clients else 0) for i in range(clients)]

    def client_loop(index: int) -> None:
        with stack.client() as c:
            for k in range(per_client[index]):
                t0 = time.monotonic()
                try:
                    r = submit(c, scans[(index + k) % len(scans)])
                except httpx.HTTPError as exc:
                    with lock:
                        report.submit_errors.append(f"{type(exc).__name__}: {exc}")
                    continue
                with lock:
                    report.submit_latency_s.append(time.monotonic() - t0)
                    report.last_submit_s = time.monotonic() - start
                    if r.status_code == 202:
                        ids.append(r.json()["id"])
                    else:
                        report.submit_5xx += r.status_code >= 500
                        report.submit_errors.append(f"{r.status_code}: {r.text[:200]}")

    def killer() -> None:
        for kind in kills:
            time.sleep(kill_every_s)
            target = pick_busy_worker(stack, rng, wait_s=kill_every_s)
            if target is None:
                continue
            kill_worker(stack, target, kind, task_seconds)
            report.kills.append((round(time.monotonic() - start, 2), kind))

    def record(kind: str) -> None:
        report.kills.append((round(time.monotonic() - start, 2), kind))

    threads = [threading.Thread(target=client_loop, args=(i,), daemon=True) for i in range(clients)]
    kill_thread = threading.Thread(target=killer, daemon=True)
    disruptors = [kill_thread]
    if disrupt is not None:  # another disruption (a broker restart), running alongside; it logs with record()
        disruptors.append(threading.Thread(target=disrupt, args=(record,), daemon=True))
    for t in [*threads, *disruptors]:
        t.start()
    with stack.client() as c:
        deadline = None
        while True:
            now = time.monotonic() - start
            counts = _counts(c, stack)
            terminal = sum(counts.get(s, 0) for s in TERMINAL)
            report.timeline.append(
                (round(now, 2), terminal, counts.get("running", 0), counts.get("queued", 0))
            )
            submitting = any(t.is_alive() for t in [*threads, *disruptors])
            if not submitting and deadline is None:
                deadline = time.monotonic() + settle_timeout_s
            if (
                not submitting
                and terminal >= len(ids)
                and counts.get("running", 0) == 0
                and not counts.get("queued")
            ):
                report.settled_s = round(now, 2)
                break
            if deadline is not None and time.monotonic() > deadline:
                break
            time.sleep(0.5)
        report.accepted = len(ids)
        report.last_kill_s = report.kills[-1][0] if report.kills else 0.0
        if report.settled_s is not None:
            report.settle_after_last_kill_s = round(report.settled_s - max(report.last_kill_s, 0.0), 2)
        audit(stack, c, ids, report)
    return report


def audit(stack: Stack, client: httpx.Client, ids: list[str], report: ChaosReport) -> None:
    """Fill the report's correctness fields from the API and the artifact tree."""
    statuses, attempts, codes, sets = Counter(), Counter(), Counter(), Counter()
    root = stack.data_dir / "artifacts" / "jobs"
    for job_id in ids:
        r = client.get(f"/jobs/{job_id}")
        if r.status_code != 200:
            report.lost += 1
            continue
        job = r.json()
        statuses[job["status"]] += 1
        attempts[job["attempts"]] += 1
        if job["status"] not in TERMINAL:
            report.lost += 1
        if job["error"]:
            codes[job["error"]["code"]] += 1
        # attempts write under jobs/<id>/attempts/ (scratch, removed when the job ends) and publish
        # a copy to jobs/<id>/published/<n>-<owner>/ (manifest last; the row points at it)
        attempt_dirs = sorted((root / job_id / "attempts").glob("*"))
        published_dirs = sorted((root / job_id / "published").glob("*"))
        full = [d for d in published_dirs if (d / "mesh.glb").is_file() and (d / "metrics.json").is_file()]
        if job["status"] == "succeeded":
            sets[len(full)] += 1
            report.duplicate_sets += len(full) > 1
            on_row = {a["key"].rsplit("/", 1)[0] for a in job_artifacts(stack, job_id)}
            report.orphan_attempt_dirs += len(attempt_dirs) + sum(
                1
                for d in published_dirs
                if d.relative_to(stack.data_dir / "artifacts").as_posix() not in on_row
            )
        else:
            report.orphan_attempt_dirs += len(attempt_dirs) + len(published_dirs)
    report.statuses = dict(statuses)
    report.stuck_running = statuses.get("running", 0)
    report.attempts = dict(sorted(attempts.items()))
    report.error_codes = dict(codes)
    report.published_sets = {str(k): v for k, v in sorted(sets.items())}


def job_artifacts(stack: Stack, job_id: str) -> list[dict]:
    """The job row's published artifact records, straight from the database."""
    from worker import jobs
    from worker.db import session_scope

    with session_scope(stack.env["C2R3D_DATABASE_URL"]) as session:
        return list(jobs.get_job(session, None, job_id).artifacts.values())


class PrivateRedis:
    """A ``redis-server`` of its own on a free loopback port, no persistence (a restart loses every
    message, the harshest case); ``kill`` / ``terminate`` and ``start`` again on the same port.
    """

    def __init__(self, logs: Path):
        from tests.worker.helpers import free_port

        self.port = free_port()
        self.logs = logs
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        from tests.worker.helpers import wait_for_port

        log = open(self.logs / "redis.log", "ab")  # noqa: SIM115  (closed with the process)
        self.proc = subprocess.Popen(
            [
                "redis-server",
                "--port",
                str(self.port),
                "--bind",
                "127.0.0.1",
                "--save",
                "",
                "--appendonly",
                "no",
            ],
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        wait_for_port(self.port, 20, self.proc)

    def kill(self, sig: int = signal.SIGKILL) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)
            self.proc.wait(timeout=20)

    def stop(self) -> None:
        if self.proc is not None:
            stop_process(self.proc)


class TcpProxy:
    """A loopback TCP forwarder (threads) in front of ``target_port``; ``down()`` closes the listener
    and every forwarded connection (the database becomes unreachable), ``up()`` listens again.
    """

    def __init__(self, target_port: int):
        from tests.worker.helpers import free_port

        self.target_port, self.port = target_port, free_port()
        self._conns: list = []
        self._listener = None
        self._lock = threading.Lock()

    def up(self) -> None:
        import socket

        listener = socket.socket()
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", self.port))
        listener.listen(64)
        self._listener = listener
        threading.Thread(target=self._accept, args=(listener,), daemon=True).start()

    def _accept(self, listener) -> None:
        import socket

        while True:
            try:
                client, _ = listener.accept()
            except OSError:
                return
            if self._listener is not listener:  # went down while accepting
                client.close()
                return
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port), timeout=5)
            except OSError:
                client.close()
                continue
            upstream.settimeout(None)  # idle pooled connections must not time out inside the proxy
            with self._lock:
                self._conns += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    @staticmethod
    def _pipe(a, b) -> None:
        import socket

        try:
            while data := a.recv(65536):
                b.sendall(data)
        except OSError:
            pass
        finally:
            for s in (a, b):
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)

    def down(self) -> None:
        import socket

        if self._listener is not None:
            with contextlib.suppress(OSError):  # wakes the accept() blocked in the other thread (Linux)
                self._listener.shutdown(socket.SHUT_RDWR)
            self._listener.close()
            self._listener = None
        with self._lock:
            conns, self._conns = self._conns, []
        for s in conns:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                s.close()


def restart_api(stack: Stack, factory: str = "service.app:create_app") -> subprocess.Popen:
    """Start a new uvicorn API (``factory``) on the stack's port (the old one must be gone), owned by the stack."""
    from tests.worker.helpers import wait_for_port

    port = int(stack.base_url.rsplit(":", 1)[1])
    log = open(stack.logs / "api.log", "ab")  # noqa: SIM115  (closed with the process)
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "--factory", factory]
        + ["--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"],
        env=stack.env,
        cwd=REPO_ROOT,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    stack.processes.append(proc)
    wait_for_port(port, 90, proc)
    return proc


def slow_multipart(scan: bytes, *, chunk: int = 256, pause_s: float = 0.05):
    """(headers, body iterator) of a ``POST /reconstruct`` multipart body sent ``chunk`` bytes at a time."""
    request = httpx.Request(
        "POST", "http://127.0.0.1/reconstruct", files={"file": ("scan.ply", scan)}, data=SUBMIT_FIELDS
    )
    body = request.read()
    headers = {"Content-Type": request.headers["Content-Type"]}

    def chunks():
        for start in range(0, len(body), chunk):
            yield body[start : start + chunk]
            time.sleep(pause_s)

    return headers, chunks


def tenant_keys(stack: Stack, *tenants_: str) -> list[str]:
    """One new API key per tenant, written straight into the stack's job store (key-less access ends)."""
    from worker import tenants
    from worker.db import session_scope

    with session_scope(stack.env["C2R3D_DATABASE_URL"]) as session:
        return [tenants.create_key(session, name) for name in tenants_]


class RawRequest:
    """One HTTP/1.1 request over a raw socket, its body sent piece by piece when the test says so
    (what httpx cannot do: stall, trickle, or keep sending after the server has answered).
    """

    def __init__(self, base_url: str, method: str, path: str, headers: dict[str, str], timeout: float = 30):
        import socket
        from urllib.parse import urlsplit

        url = urlsplit(base_url)
        self.sock = socket.create_connection((url.hostname, url.port), timeout=timeout)
        head = "".join(f"{k}: {v}\r\n" for k, v in {"Host": url.netloc, **headers}.items())
        self.sock.sendall(f"{method} {path} HTTP/1.1\r\n{head}\r\n".encode())
        self.sent = 0

    def send(self, data: bytes) -> bool:
        """Send body bytes; False when the server has stopped reading (reset or closed)."""
        try:
            self.sock.sendall(data)
        except OSError:  # BrokenPipe, ConnectionReset: it answered and closed
            return False
        self.sent += len(data)
        return True

    def send_chunk(self, data: bytes) -> bool:
        """One chunk of a ``Transfer-Encoding: chunked`` body (empty ``data``: the last chunk)."""
        return self.send(f"{len(data):x}\r\n".encode() + data + b"\r\n")

    def answered(self, wait_s: float = 0.0) -> bool:
        import select

        return bool(select.select([self.sock], [], [], wait_s)[0])

    def response(self) -> tuple[int, dict[str, str], bytes]:
        """(status, lower-cased headers, body) of a response with a Content-Length."""
        data = b""
        while b"\r\n\r\n" not in data:
            piece = self.sock.recv(65536)
            if not piece:
                break
            data += piece
        head, _, body = data.partition(b"\r\n\r\n")
        lines = head.decode("latin-1").split("\r\n")
        headers = dict(
            (k.strip().lower(), v.strip()) for k, _, v in (line.partition(":") for line in lines[1:])
        )
        length = int(headers.get("content-length", len(body)))
        while len(body) < length:
            piece = self.sock.recv(65536)
            if not piece:
                break
            body += piece
        return int(lines[0].split()[1]), headers, body

    def closed_by_server(self, wait_s: float) -> bool:
        """True when the server closes the connection within ``wait_s`` (recv sees EOF or a reset)."""
        self.sock.settimeout(wait_s)
        try:
            while True:
                if not self.sock.recv(65536):
                    return True
        except TimeoutError:
            return False
        except OSError:
            return True

    def close(self) -> None:
        self.sock.close()


def multipart_head(filename: str = "scan.ply", field: str = "file", boundary: str = "B") -> bytes:
    """The opening of a one-file ``multipart/form-data`` body (boundary ``B``)."""
    return (
        f'--{boundary}\r\nContent-Disposition: form-data; name="{field}"; filename="{filename}"\r\n'
        "Content-Type: application/octet-stream\r\n\r\n"
    ).encode()
