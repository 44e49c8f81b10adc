"""Shared helpers of the worker and service tests: synthetic scans, stand-in reconstructions,
throw-away PostgreSQL databases, free ports, bounded process handling.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from models.io import write_cloud
from models.pipeline import ReconstructionResult
from models.structures import Mesh, PointCloud

POSTGRES_ADMIN_URL = "postgresql+psycopg2://postgres@127.0.0.1:5432/test"
REDIS_HOST, REDIS_PORT = "127.0.0.1", 6379


def sphere_cloud(n: int = 2000, radius: float = 50.0, seed: int = 0) -> PointCloud:
    """points: (n, 3) float32 on a sphere of ``radius`` mm"""
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return PointCloud(points=(p * radius).astype(np.float32), units="mm")


def write_scan(path: Path, n: int = 2000, seed: int = 0) -> Path:
    write_cloud(sphere_cloud(n, seed=seed), path, format=path.suffix.lstrip(".") or "ply")
    return path


def standin_reconstruct(cloud, options, progress):
    """A fast stand-in for ``models.pipeline.reconstruct``: the cloud's bounding box as the mesh,
    reporting the pipeline's stage names.
    """
    for stage in ("subsample", "validate", "clean", "normalise", "normals", "reconstruct", "metrics"):
        progress(stage, 0.0)
        progress(stage, 1.0)
    lo, hi = cloud.points.min(axis=0), cloud.points.max(axis=0)
    box = trimesh.creation.box(bounds=np.stack([lo, hi]))
    mesh = Mesh.from_trimesh(box, units=cloud.units)
    return ReconstructionResult(
        mesh=mesh,
        metrics={"points": len(cloud), "watertight": True, "nan": float("nan")},
        completed=None,
        timings={"reconstruct": 0.01, "total": 0.02},
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, timeout: float, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"process exited with {proc.returncode} before port {port} opened")
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return
        time.sleep(0.1)
    raise TimeoutError(f"port {port} did not open within {timeout} s")


def stop_process(proc: subprocess.Popen, timeout: float = 15) -> None:
    """SIGTERM the process group, then SIGKILL it if it does not exit."""
    from worker.supervise import stop_process_group

    stop_process_group(proc, timeout)


@contextlib.contextmanager
def postgres_database():
    """A uniquely named PostgreSQL database, dropped afterwards; yields its SQLAlchemy URL."""
    from sqlalchemy import create_engine, text

    name = f"c2r3d_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(POSTGRES_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield POSTGRES_ADMIN_URL.rsplit("/", 1)[0] + f"/{name}"
    finally:
        from worker.db import dispose_all

        dispose_all()
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def redis_test_db() -> int:
    """A Redis db number for this run (db 0 belongs to others on the shared machine)."""
    return 9 + (os.getpid() % 6)


@dataclass
class TricklingReceiver:
    url: str
    connections: list[float] = field(default_factory=list)
    """monotonic times at which a delivery connected"""


@contextlib.contextmanager
def trickling_receiver(interval: float = 0.2) -> Iterator[TricklingReceiver]:
    """A webhook receiver that answers its status line at once, then one header byte every
    ``interval`` seconds until the client goes away: every read returns in time, the answer never ends.
    """
    listener = socket.create_server(("127.0.0.1", 0))
    receiver = TricklingReceiver(url=f"http://127.0.0.1:{listener.getsockname()[1]}/hook")
    stop = threading.Event()

    def trickle(conn: socket.socket) -> None:
        with conn:
            try:
                conn.recv(65536)
                conn.sendall(b"HTTP/1.1 200 OK\r\nX-Slow: ")
                while not stop.wait(interval):
                    conn.sendall(b"x")
            except OSError:
                return

    def serve() -> None:
        while not stop.is_set():
            try:
                conn, _ = listener.accept()
            except OSError:
                return
            receiver.connections.append(time.monotonic())
            threading.Thread(target=trickle, args=(conn,), daemon=True).start()

    threading.Thread(target=serve, daemon=True).start()
    try:
        yield receiver
    finally:
        stop.set()
        listener.close()
