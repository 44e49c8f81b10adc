"""Key-less loopback access (the quickstart) answers only loopback Host names: a web page that
rebinds its own domain to 127.0.0.1 still sends that domain, and is refused (DNS rebinding).
"""

from __future__ import annotations

import httpx
import pytest

from service.app import create_app
from tests.service.conftest import assert_error
from worker.db import dispose_all, init_db
from worker.settings import Settings

pytestmark = pytest.mark.anyio

DEFAULT_HOSTS = Settings.model_fields["loopback_hosts"].default


@pytest.fixture
def anyio_backend():
    return "asyncio"


@pytest.fixture
def keyless_app(tmp_path):
    settings = Settings(data_dir=tmp_path, loopback_hosts=DEFAULT_HOSTS)
    init_db(settings.resolved_database_url)
    yield create_app(settings, sender=lambda job_id: None)
    dispose_all()


async def _get(app, host: str, path: str = "/jobs", origin: str | None = None) -> httpx.Response:
    transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 5555))
    headers = {"host": host} | ({"origin": origin} if origin else {})
    async with httpx.AsyncClient(transport=transport, base_url="http://127.0.0.1") as c:
        return await c.get(path, headers=headers)


@pytest.mark.parametrize("host", ["127.0.0.1:8000", "localhost:8000", "LOCALHOST", "[::1]:8000", "127.0.0.1"])
async def test_keyless_loopback_answers_loopback_host_names(keyless_app, host):
    assert (await _get(keyless_app, host)).status_code == 200


@pytest.mark.parametrize("host", ["attacker.example", "attacker.example:8000", "127.0.0.1.nip.io", ""])
async def test_keyless_loopback_refuses_any_other_host_with_403(keyless_app, host):
    body = assert_error(await _get(keyless_app, host), 403, "host_not_allowed")
    assert "loopback" in body["message"] and body["details"]["allowed"] == DEFAULT_HOSTS


async def test_a_request_with_an_api_key_is_not_held_to_loopback_hosts(tmp_path):
    from worker.db import session_scope
    from worker.tenants import create_key

    settings = Settings(data_dir=tmp_path, loopback_hosts=DEFAULT_HOSTS)
    init_db(settings.resolved_database_url)
    with session_scope(settings.resolved_database_url) as s:
        key = create_key(s, "acme")
    app = create_app(settings, sender=lambda job_id: None)
    transport = httpx.ASGITransport(app=app, client=("203.0.113.7", 5555))
    async with httpx.AsyncClient(transport=transport, base_url="http://scanner-gw.factory.example") as c:
        assert (await c.get("/jobs", headers={"X-API-Key": key})).status_code == 200
    dispose_all()


async def test_cors_is_closed_by_default(keyless_app):
    r = await _get(keyless_app, "127.0.0.1:8000", origin="https://elsewhere.example")
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers


async def test_cors_origins_open_the_api_to_named_origins_only(tmp_path):
    settings = Settings(data_dir=tmp_path, cors_origins=["https://twin.factory.example"])
    init_db(settings.resolved_database_url)
    app = create_app(settings, sender=lambda job_id: None)
    named = await _get(app, "127.0.0.1", origin="https://twin.factory.example")
    other = await _get(app, "127.0.0.1", origin="https://elsewhere.example")
    assert named.headers["access-control-allow-origin"] == "https://twin.factory.example"
    assert "access-control-allow-origin" not in other.headers
    dispose_all()
