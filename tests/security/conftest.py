"""In-process app fixtures of the security tests (the service suite's, reused), plus two tenants' keys."""

from __future__ import annotations

import pytest

from tests.service.conftest import Recorder, anyio_backend, app, assert_error, client, sender, settings  # noqa: F401
from worker import tenants
from worker.db import session_scope


@pytest.fixture
def keys(settings):  # noqa: F811
    """(alpha key, beta key): two tenants' API keys (so key-less loopback access is off)."""
    with session_scope(settings.resolved_database_url) as session:
        return tenants.create_key(session, "alpha"), tenants.create_key(session, "beta")
