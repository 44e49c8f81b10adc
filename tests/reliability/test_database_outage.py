"""The job store becomes unreachable (issue table row 11, "DB locked -> 503"): a TCP proxy in front
of PostgreSQL is closed and reopened under a real app; every answer is the JSON error shape."""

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
