from __future__ import annotations

import httpx
import pytest

from service.app import create_app
from tests.worker.helpers import standin_reconstruct
from worker.artifacts import LocalArtifactStore
from worker.db import dispose_all, init_db
from worker.runner import run_job
from worker.settings import Settings


@pytest.fixture
def anyio_backend():
    return "asyncio"


@pytest.fixture
def settings(tmp_path):
    s = Settings(
        data_dir=tmp_path,
        max_upload_bytes=1024**2,
        max_part_bytes=64 * 1024,
        lease_seconds=5,
        webhook_allow_private=False,
        webhook_secret="test-webhook-secret",
        rate_limit_per_minute=1000,
    )
    init_db(s.resolved_database_url)
    yield s
    dispose_all()


class Recorder:
    """TaskSender that records job ids (unit tests run the jobs themselves with ``run``)."""

    def __init__(self, settings):
        self.settings, self.sent = settings, []

    def __call__(self, job_id: str) -> None:
        self.sent.append(job_id)

    def run(self, job_id: str, reconstruct=standin_reconstruct):
        store = LocalArtifactStore(self.settings.resolved_artifact_root)
        return run_job(job_id, settings=self.settings, store=store, reconstruct=reconstruct)


@pytest.fixture
def sender(settings):
    return Recorder(settings)


@pytest.fixture
def app(settings, sender):
    return create_app(settings, sender=sender)


@pytest.fixture
async def client(app):
    transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 5555))
    async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as c:
        yield c


@pytest.fixture
async def remote_client(app):
    """A client that is not on loopback."""
    transport = httpx.ASGITransport(app=app, client=("203.0.113.7", 5555))
    async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as c:
        yield c


def assert_error(response: httpx.Response, status: int, code: str | None = None) -> dict:
    """The one JSON error shape with the expected status (and code)."""
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"} and set(body["error"]) == {"code", "message", "details"}
    if code is not None:
        assert body["error"]["code"] == code, body
    return body["error"]
