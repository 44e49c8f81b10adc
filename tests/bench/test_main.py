"""python -m bench: command lines of the registered benches and the run record."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

import bench.__main__ as runner
from bench.env import QUICK_RESULTS


def test_command_quick_points_the_result_into_the_quick_folder():
    cmd = runner.command(runner.BENCHES["parse_speed"], quick=True)
    assert cmd[:3] == [sys.executable, "-m", "bench.parse_speed"]
    assert cmd[-2:] == ["--out", str(QUICK_RESULTS / "parse_speed.json")]


def test_command_full_uses_the_bench_defaults():
    assert runner.command(runner.BENCHES["quality"], quick=False) == [sys.executable, "-m", "bench.quality"]


def test_command_without_quick_mode_is_none_and_says_why():
    b = runner.BENCHES["service_load"]
    assert runner.command(b, quick=True) is None
    assert "docs/service.md" in b.skip_quick


def test_run_bench_records_a_skipped_bench_with_machine_and_commit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    monkeypatch.setattr(runner, "QUICK_RESULTS", tmp_path)
    entry = runner.run_bench("service_load", quick=True)
    assert entry["status"].startswith("skipped: ")
    record = json.loads((tmp_path / "runs.json").read_text())["service_load"]
    assert record["machine"]["cores"] >= 1 and record["commit"] and len(record["load_average"]) == 3
