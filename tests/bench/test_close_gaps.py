"""bench.close_gaps: rows per release and closing size, resumable, published with the carton."""

from __future__ import annotations

import json

import pytest

import bench.close_gaps as close_gaps


@pytest.mark.slow
def test_a_quick_run_measures_each_release_and_size_resumes_and_publishes(tmp_path, monkeypatch):
    monkeypatch.setattr(close_gaps, "METHODS", ("grid-prior-solid",))
    rows_file = tmp_path / "rows.jsonl"
    close_gaps.measure((0, 1), rows_file, quick=True)
    rows = [json.loads(line) for line in rows_file.read_text().splitlines()]
    # sizes 0 and 3, each on the carton and one thin-walled and one solid val input
    assert len(rows) == 6 and sorted({r["close_gaps"] for r in rows}) == [0, 3]
    close_gaps.measure((0, 1), rows_file, quick=True)
    assert len(rows_file.read_text().splitlines()) == 6
    result = close_gaps.publish(rows, tmp_path / "out.json", tmp_path / "out.md")
    assert [r["candidate"] for r in result["carton"]] == [
        "grid-prior-solid close_gaps=0",
        "grid-prior-solid close_gaps=3",
    ]
    carton = {r["close_gaps"]: r for r in rows if r["group"] == "carton"}
    assert carton[3]["genus"] < carton[0]["genus"]  # closing removes the carton's tunnels
    assert "grid-prior-solid close_gaps=3 |" in (tmp_path / "out.md").read_text()
