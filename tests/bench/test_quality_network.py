"""bench/quality_network.py summaries and its section of docs/benchmarks.md, from fixture rows."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench import quality_network, report


def _row(part: str, family: str, method: str, iou: float | None, error: bool = False) -> dict:
    row = {"part": part, "family": family, "method": method, "input_points": 9000, "seconds": 2.0}
    if error:
        row["error"] = "ReconstructionFailed: empty"
    else:
        row.update({"chamfer_l1": 0.02, "fscore@0.01": 0.5, "normal_consistency": 0.8, "iou": iou})
        row["watertight"] = method != "poisson"
    return row


ROWS = [
    _row("a", "plate", "c2r3d-nocomplete", 0.3),
    _row("b", "gear", "c2r3d-nocomplete", 0.5),
    _row("a", "plate", "ablation-no_dc", None, error=True),
    _row("b", "gear", "ablation-no_dc", 0.2),
    _row("a", "plate", "poisson", 0.6),
    _row("b", "gear", "poisson", 0.8),
]


def test_summary_keeps_the_methods_in_run_order_and_counts_failures():
    summary = quality_network.summarise(ROWS)
    assert list(summary) == ["c2r3d-nocomplete", "ablation-no_dc", "poisson"]
    assert summary["c2r3d-nocomplete"]["mean"]["iou"] == pytest.approx(0.4)
    assert summary["ablation-no_dc"]["failed"] == 1 and summary["ablation-no_dc"]["mean"]["iou"] == 0.2
    assert summary["poisson"]["watertight_share"] == 0.0


def test_family_table_has_a_row_per_family_and_marks_missing_numbers():
    table = quality_network.family_table(quality_network.summarise(ROWS))
    lines = table.splitlines()
    assert lines[0] == "| family | c2r3d-nocomplete | ablation-no_dc | poisson |"
    assert "| gear | 0.50 | 0.20 | 0.80 |" in lines and "| plate | 0.30 | n/a | 0.60 |" in lines


def test_unknown_method_is_refused_before_any_work(tmp_path: Path):
    with pytest.raises(ValueError, match="nope"):
        quality_network.evaluate(tmp_path, tmp_path, methods=("poisson", "nope"))


def test_report_section_has_tables_figure_and_baseline(tmp_path: Path):
    results = tmp_path / "results"
    results.mkdir()
    payload = {
        "rows": ROWS,
        "summary": quality_network.summarise(ROWS),
        "machine": "Fixture CPU 9000, 2 torch threads",
        "wall_s": 12.0,
        "settings": {
            "preset": "tripod-2-views",
            "resolution": 128,
            "n_samples": 50000,
            "normalise": "unit_cube",
        },
    }
    (results / "quality_network.json").write_text(json.dumps(payload))
    text = report.build(results, tmp_path / "docs" / "benchmarks.md", tmp_path / "docs" / "figures")
    section = text[text.index("## Occupancy network, its ablations") :]
    assert "Fixture CPU 9000" in section and "| ablation-no_dc | 2 (1) |" in section
    assert "| plate | 0.30 | n/a | 0.60 |" in section
    assert "screened Poisson and ball pivoting, same inputs, same run" in section
    assert (tmp_path / "docs" / "figures" / "quality_network.png").read_bytes()[:4] == b"\x89PNG"
