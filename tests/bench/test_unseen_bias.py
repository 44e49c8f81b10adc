"""bench.unseen_bias: rows per bias, resumable, published as one table per input group."""

from __future__ import annotations

import json

import pytest

from bench.unseen_bias import measure, publish


@pytest.mark.slow
def test_quick_run_measures_each_bias_resumes_and_publishes_a_table_per_group(tmp_path):
    rows_file = tmp_path / "rows.jsonl"
    measure((0, 1), True, rows_file)
    rows = [json.loads(line) for line in rows_file.read_text().splitlines()]
    assert sorted({r["unseen_bias"] for r in rows}) == [0.0, 1.0]
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    measure((0, 1), True, rows_file)  # every row is there: nothing is measured again
    assert len(rows_file.read_text().splitlines()) == 4
    result = publish(rows, tmp_path / "out.json", tmp_path / "out.md", quick=True)
    assert set(result["by_group"]) == {"thin-walled, tripod-2-views", "solid, tripod-2-views"}
    doc = (tmp_path / "out.md").read_text()
    assert "grid-prior-solid unseen_bias=0 |" in doc and "grid-prior-solid unseen_bias=1 |" in doc
