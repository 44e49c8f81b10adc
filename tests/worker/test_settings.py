from __future__ import annotations

import pytest
from pydantic import ValidationError

from worker.settings import Settings


def test_settings_visibility_timeout_must_exceed_time_limit():
    with pytest.raises(ValidationError):
        Settings(task_time_limit=3600, visibility_timeout=3600)


def test_settings_read_from_prefixed_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("C2R3D_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("C2R3D_MAX_ATTEMPTS", "7")
    s = Settings()
    assert s.max_attempts == 7 and s.resolved_database_url == f"sqlite:///{tmp_path.resolve()}/jobs.sqlite3"
    assert s.resolved_artifact_root == (tmp_path / "artifacts").resolve()
