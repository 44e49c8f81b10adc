"""Process logging from the settings: level, text or JSON lines, one handler however often configured."""

from __future__ import annotations

import json
import logging

import pytest
from pydantic import ValidationError

from worker.logs import configure_logging
from worker.settings import Settings


@pytest.fixture
def restore_root():
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    root.handlers[:], root.level = handlers, level


def test_json_logs_are_one_object_per_line_with_the_traceback(tmp_path, restore_root, capsys):
    configure_logging(Settings(data_dir=tmp_path, log_format="json", log_level="warning"))
    log = logging.getLogger("c2r3d.test")
    log.info("not shown at warning")
    try:
        raise ValueError("boom")
    except ValueError:
        log.exception("job %s failed", "j1")
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    entry = json.loads(lines[0])
    assert (
        entry["level"] == "error" and entry["logger"] == "c2r3d.test" and entry["message"] == "job j1 failed"
    )
    assert "ValueError: boom" in entry["exception"] and entry["time"].endswith("Z")


def test_configuring_again_replaces_the_handler_instead_of_doubling_lines(tmp_path, restore_root, capsys):
    for _ in range(3):
        configure_logging(Settings(data_dir=tmp_path, log_format="text"))
    logging.getLogger("c2r3d.test").info("once")
    assert capsys.readouterr().err.count("once") == 1


def test_an_unknown_log_level_or_format_is_refused_at_start_up(tmp_path):
    with pytest.raises(ValidationError):
        Settings(data_dir=tmp_path, log_level="loud")
    with pytest.raises(ValidationError):
        Settings(data_dir=tmp_path, log_format="xml")
