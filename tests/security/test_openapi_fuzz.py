"""schemathesis against the service's own OpenAPI (issue table row 7, bounded): generated requests
for every operation, in-process, as the local tenant (before, the client was refused 401 on every
authenticated route, so only the 401 answer was fuzzed); no 5xx, only documented status codes, and
every answer's content type, body and headers as documented. The 405 Allow header is a known
finding (docs/reliability.md), so that check is not asserted. The stateful walk through the OpenAPI
links is ``test_openapi_stateful.py``.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, given  # noqa: E402
from hypothesis import settings as hypothesis_settings  # noqa: E402
from schemathesis.checks import (  # noqa: E402
    content_type_conformance,
    not_a_server_error,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from service.app import create_app  # noqa: E402
from worker.db import init_db  # noqa: E402
from worker.settings import Settings  # noqa: E402

EXAMPLES = int(os.environ.get("C2R3D_FUZZ_EXAMPLES", "15"))
"""generated requests per operation and store (bounded: the whole module runs in ~30 s; a long run
sets ``C2R3D_FUZZ_EXAMPLES``, e.g. 2000)"""


def _app(database_url: str | None = None):
    """The app on a throw-away data directory (removed at exit) and job store (SQLite there, or
    the given database); the sender drops the tasks.
    """
    folder = Path(tempfile.mkdtemp(prefix="c2r3d-openapi-"))
    atexit.register(shutil.rmtree, folder, True)
    settings = Settings(
        data_dir=folder,
        database_url=database_url,
        max_upload_bytes=1024**2,
        rate_limit_per_minute=100_000,
        poll_rate_per_second=100_000,
        api_keys_required=False,  # schemathesis' client is not on loopback: without this every answer is 401
    )
    init_db(settings.resolved_database_url)
    return create_app(settings, sender=lambda job_id: None)


schema = schemathesis.openapi.from_asgi("/openapi.json", _app())


CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
    response_headers_conformance,
]


@schema.parametrize()
@hypothesis_settings(
    max_examples=EXAMPLES, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck)
)
def test_generated_requests_get_no_5xx_and_documented_bodies(case):
    case.call_and_validate(checks=CHECKS)


@pytest.fixture(scope="module")
def postgresql_schema():
    """The same app on a throw-away PostgreSQL job store (the machine's server on 127.0.0.1:5432):
    the errors a store raises differ (a metadata filter, a cursor, a lock), so both are fuzzed.
    """
    from tests.worker.helpers import postgres_database

    with postgres_database() as url:
        yield schemathesis.openapi.from_asgi("/openapi.json", _app(url))


@pytest.mark.integration
def test_generated_requests_on_postgresql_get_no_5xx_and_documented_bodies(postgresql_schema):
    operations = [result.ok() for result in postgresql_schema.get_all_operations()]
    assert len(operations) > 15
    calls = []
    for operation in operations:

        @given(case=operation.as_strategy())
        @hypothesis_settings(
            max_examples=EXAMPLES, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck)
        )
        def generated(case):
            calls.append(case.call_and_validate(checks=CHECKS).status_code)

        generated()
    assert len(calls) >= 5 * len(operations) and max(calls) < 500


def test_a_405_allow_header_lists_every_method_of_the_path():
    """``/jobs/{id}`` has a GET and a DELETE route; Starlette alone answered ``Allow: GET`` (ST205)."""
    from starlette.testclient import TestClient

    with TestClient(_app()) as client:
        r = client.request("PUT", "/jobs/00000000000000000000000000000000")
    assert r.status_code == 405 and r.json()["error"]["code"] == "method_not_allowed"
    assert r.headers["allow"] == "DELETE, GET", r.headers
