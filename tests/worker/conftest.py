from __future__ import annotations

import pytest

from tests.worker.helpers import postgres_database
from worker.artifacts import LocalArtifactStore
from worker.db import dispose_all, init_db
from worker.settings import Settings


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.integration)])
def settings(request, tmp_path):
    """Settings on a fresh job store: SQLite in tmp_path, or a throw-away PostgreSQL database."""
    if request.param == "sqlite":
        s = Settings(data_dir=tmp_path, lease_seconds=5, max_attempts=2, webhook_secret="test-webhook-secret")
        init_db(s.resolved_database_url)
        yield s
        dispose_all()
        return
    with postgres_database() as url:
        s = Settings(
            data_dir=tmp_path,
            database_url=url,
            lease_seconds=5,
            max_attempts=2,
            webhook_secret="test-webhook-secret",
        )
        init_db(url)
        yield s


@pytest.fixture
def store(settings):
    return LocalArtifactStore(settings.resolved_artifact_root)
