"""The job store becomes unreachable or locked (issue table row 11, "DB locked -> 503"): a TCP proxy
in front of PostgreSQL is closed and reopened under a real app; a SQLite store's write lock is held
by another connection past its busy timeout. Every answer is the JSON error shape.
"""

from __future__ import annotations

import asyncio
import time

import httpx
import pytest

from service.app import create_app
from tests.reliability.harness import TcpProxy, scan_bytes
from tests.worker.helpers import REDIS_HOST, REDIS_PORT, postgres_database, redis_test_db
from worker.db import dispose_all, init_db
from worker.settings import Settings

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def test_database_outage_answers_503_with_retry_after_and_recovers(tmp_path):
    with postgres_database() as url:
        proxy = TcpProxy(5432)
        proxy.up()
        try:
            proxied = url.replace("127.0.0.1:5432", f"127.0.0.1:{proxy.port}")
            settings = Settings(
                data_dir=tmp_path,
                database_url=proxied,
                broker_url=f"redis://{REDIS_HOST}:{REDIS_PORT}/{redis_test_db()}",
            )
            init_db(proxied)
            asyncio.run(scenario(settings, proxy, tmp_path))
        finally:
            proxy.down()
            dispose_all()


async def scenario(settings: Settings, proxy: TcpProxy, tmp_path) -> None:
    sent: list[str] = []
    app = create_app(settings, sender=sent.append)
    transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 5555))
    async with httpx.AsyncClient(transport=transport, base_url="http://testserver", timeout=30) as c:
        files = {"file": ("scan.ply", scan_bytes(400))}
        r = await c.post("/reconstruct", files=files, data={"method": "poisson"})
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]

        proxy.down()
        t0 = time.monotonic()
        ready = await c.get("/readyz")
        assert ready.status_code == 503 and "database" in ready.json()["error"]["details"]["checks"]
        for call in (
            c.get(f"/jobs/{job_id}"),
            c.get("/jobs"),
            c.post(f"/jobs/{job_id}/cancel"),
            c.post("/reconstruct", files=files, data={"method": "poisson"}),
        ):
            r = await call
            assert r.status_code == 503, r.text
            assert r.json()["error"]["code"] == "database_unavailable" and int(r.headers["retry-after"]) > 0
        took = time.monotonic() - t0
        assert took < 20, took
        incoming = settings.data_dir / "incoming"
        assert not incoming.exists() or not any(incoming.iterdir())  # no staged leftovers of the refused POST
        assert len(sent) == 1

        proxy.up()
        r = await c.get(f"/jobs/{job_id}")
        assert r.status_code == 200 and r.json()["status"] == "queued", r.text
        ready = await c.get("/readyz")
        assert ready.json().get("checks", {}).get("database", {}).get("ok") is True, ready.text


@pytest.mark.slow
@pytest.mark.timeout(150)
def test_a_locked_sqlite_store_answers_503_after_its_busy_timeout_and_reads_go_on(tmp_path):
    """Another process holds SQLite's write lock (``BEGIN IMMEDIATE``) past the store's 30 s busy
    timeout: a write answers 503 ``database_unavailable`` with Retry-After, reads keep working (WAL),
    and once the lock is gone the same write succeeds.
    """
    import sqlite3

    settings = Settings(data_dir=tmp_path, broker_url=f"redis://{REDIS_HOST}:{REDIS_PORT}/{redis_test_db()}")
    init_db(settings.resolved_database_url)
    try:
        asyncio.run(locked_scenario(settings, sqlite3))
    finally:
        dispose_all()


async def locked_scenario(settings: Settings, sqlite3) -> None:
    app = create_app(settings, sender=lambda job_id: None)
    transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 5555))
    async with httpx.AsyncClient(transport=transport, base_url="http://testserver", timeout=120) as c:
        r = await c.post(
            "/reconstruct", files={"file": ("scan.ply", scan_bytes(400))}, data={"method": "poisson"}
        )
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
        holder = sqlite3.connect(settings.data_dir / "jobs.sqlite3", isolation_level=None)
        try:
            holder.execute("BEGIN IMMEDIATE")  # the write lock, held by "another process"
            read = await c.get(f"/jobs/{job_id}")
            assert read.status_code == 200, read.text  # WAL: readers are not blocked by the writer
            t0 = time.monotonic()
            r = await c.post(f"/jobs/{job_id}/cancel")
            waited = time.monotonic() - t0
            assert r.status_code == 503, r.text
            assert r.json()["error"]["code"] == "database_unavailable" and int(r.headers["retry-after"]) > 0
            assert 25 < waited < 90, waited  # the 30 s busy timeout, then a typed answer, not a hang
        finally:
            holder.execute("ROLLBACK")
            holder.close()
        r = await c.post(f"/jobs/{job_id}/cancel")
        assert r.status_code == 200 and r.json()["status"] == "cancelled", r.text
