"""bench.api_memory: two runs (default budget and the baseline), answers counted, a table published."""

from __future__ import annotations

import pytest

from bench.api_memory import MARK_END, MARK_START, main, publish


@pytest.mark.slow
@pytest.mark.integration
def test_a_small_run_measures_both_budgets_and_writes_the_table_between_the_markers(tmp_path):
    out = str(tmp_path / "out.json")
    result = main(["--clients", "3", "--megabytes", "2", "--per-parse-mb", "1,4", "--out", out, "--no-docs"])
    small, large = result["per_parse"]
    assert small["points"] < large["points"] and 0 <= small["peak_mib"] <= large["peak_mib"]
    assert [run["parse_check_concurrency"] for run in result["runs"]] == [2, 3]
    for run in result["runs"]:
        assert run["statuses"] == {"202": 3}
        assert run["rss_peak_mib"] >= run["rss_before_mib"] > 0
    doc = tmp_path / "reliability.md"
    doc.write_text(f"before\n{MARK_START}\nold\n{MARK_END}\nafter\n")
    publish(result, doc)
    text = doc.read_text()
    assert text.startswith("before\n") and text.endswith("after\n") and "old" not in text
    assert "| 2 (default) | 3 x 202 |" in text and "| 3 (every parse at once: the baseline) |" in text
    assert "| 4 MB | 333,333 |" in text
