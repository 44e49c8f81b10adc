"""docs/benchmarks.md generation from fixture results (no benchmark is run; fast)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench import report
from bench.quality import summarise

MACHINE = {"cpu": "Fixture CPU 9000", "cores": 2, "gpu": None, "python": "3.11"}


def _row(method: str, group: str, f1: float | None, status: str = "ok", learned: bool = False) -> dict:
    row = {
        "case": "00 plate",
        "group": group,
        "family": "plate",
        "method": method,
        "learned": learned,
        "points": 1000,
        "units": "mm",
        "status": status,
    }
    if status == "ok":
        row.update(
            {
                "seconds": 2.0,
                "watertight": True,
                "components": 1,
                "cd_l1": 0.01,
                "cd_l2": 1e-4,
                "f@0.5%": f1 / 2,
                "f@1%": f1,
                "f@2%": min(1.0, f1 * 1.2),
                "f@1cm": 0.9,
                "f@1.5cm": 0.95,
                "f@2cm": 0.97,
                "nc": 0.9,
                "iou": 0.8,
                "fidelity@1%diag": 0.99,
                "fidelity_mean": 0.001,
            }
        )
    return row


def _quality_fixture() -> dict:
    rows = [
        _row("poisson", "clean", 0.600),
        _row("poisson", "clean", 0.800),  # a second part: the table shows the mean, 0.700
        _row("alpha", "clean", 0.500),
        _row("c2r3d-nocomplete", "clean", None, status="weights unavailable", learned=True),
    ]
    return {
        "bench": "quality",
        "machine": MACHINE,
        "commit": "abc1234",
        "load_average": [3.0, 2.0, 1.0],
        "load_average_after": [4.0, 2.0, 1.0],
        "mode": "quick",
        "wall_seconds": 12.0,
        "config": {"parts": [0], "presets": ["clean"], "methods": ["poisson", "alpha"], "resolution": 64},
        "convention": "unit cube of the reference (Occupancy Networks)",
        "baseline": "screened Poisson (poisson)",
        "rows": rows,
        "by_group": summarise(rows, "group"),
        "by_family": summarise(rows, "family"),
    }


@pytest.fixture
def results(tmp_path: Path) -> Path:
    folder = tmp_path / "results"
    (folder / "quick").mkdir(parents=True)
    (folder / "quick" / "quality.json").write_text(json.dumps(_quality_fixture()))
    # a bench nobody registered a renderer for: shown as a generic table of its rows
    (folder / "mystery.json").write_text(
        json.dumps({"machine": "Other CPU, 2 cores", "rows": [{"case": "x", "seconds": 1.5}]})
    )
    # a registered bench whose JSON lost a field the renderer needs: falls back, does not crash
    (folder / "meshing.json").write_text(json.dumps({"machine": MACHINE, "rows": [{"shape": "sphere"}]}))
    return folder


def test_build_quality_section_names_machine_commit_convention_and_baseline(results: Path, tmp_path: Path):
    doc, figures = tmp_path / "docs" / "benchmarks.md", tmp_path / "docs" / "figures"
    text = report.build(results, doc, figures)
    assert doc.read_text() == text
    quality = text[text.index("## Quality") :]
    quality = quality[: quality.index("\n## ", 1)] if "\n## " in quality[1:] else quality
    assert "Fixture CPU 9000, 2 cores, no GPU" in quality
    assert "`abc1234`" in quality
    assert "load average 3.0 -> 4.0" in quality
    assert "mode: quick" in quality
    assert (
        "Convention: unit cube of the reference (Occupancy Networks). Baseline: screened Poisson" in quality
    )
    # the mean over the two poisson parts, and the learned method without weights has no number
    assert "| poisson | 2/2 | " in quality and "| 0.700 |" in quality
    assert "| c2r3d-nocomplete | 0/1 | weights unavailable |" in quality
    assert "**c2r3d-nocomplete**: weights unavailable" in quality


def test_build_writes_the_quality_bar_chart_as_png(results: Path, tmp_path: Path):
    doc, figures = tmp_path / "docs" / "benchmarks.md", tmp_path / "docs" / "figures"
    text = report.build(results, doc, figures)
    png = figures / "quality_bars.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "![quality_bars.png](figures/quality_bars.png)" in text


def test_build_unknown_and_changed_results_still_render(results: Path, tmp_path: Path):
    text = report.build(results, tmp_path / "b.md", tmp_path / "figures")
    assert "## mystery" in text and "| x | 1.5 |" in text and "Other CPU, 2 cores" in text
    assert "renderer fell back to a generic table: KeyError" in text


def test_build_prefers_a_full_result_over_a_quick_one(results: Path, tmp_path: Path):
    full = _quality_fixture() | {"mode": "full", "commit": "fff9999"}
    (results / "quality.json").write_text(json.dumps(full))
    text = report.build(results, tmp_path / "b.md", tmp_path / "figures")
    assert "`fff9999`" in text and "`abc1234`" not in text


def _scale_row(method: str, n: int, seconds: float) -> dict:
    return {
        "points": n,
        "method": method,
        "threads": 2,
        "status": "ok",
        "load": 0.01,
        "preprocess": 0.1,
        "reconstruct": seconds,
        "metrics": 0.1,
        "total": seconds + 0.2,
        "used_points": n,
        "faces": 100,
        "watertight": True,
        "peak_rss_bytes": 600_000_000,
        "rss_after_imports_bytes": 500_000_000,
    }


def test_build_scale_section_fits_slopes_and_quotes_the_paper_beside_the_network(tmp_path: Path):
    from bench.scale import slopes

    rows = [
        _scale_row(m, n, s * n / 1000) for m, s in (("poisson", 0.5), ("c2r3d", 2.0)) for n in (1000, 10_000)
    ]
    payload = {
        "machine": MACHINE,
        "commit": "abc1234",
        "load_average": [1.0, 1.0, 1.0],
        "config": {"max_points": 200_000},
        "input": "fixture",
        "rows": rows,
        "slopes": slopes(rows, 2),
        "slope_threads": 2,
        "thread_ratio": [],
    }
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "scale.json").write_text(json.dumps(payload))
    text = report.build(folder, tmp_path / "b.md", tmp_path / "figures")
    assert "fell back" not in text
    assert "c2r3d, 1,000 points: 2.2 s end to end" in text and "13.2 s on an RTX 4070" in text
    assert (tmp_path / "figures" / "scale_loglog.png").exists()


def test_a_quality_result_assembled_from_cached_rows_reports_the_rows_seconds():
    from bench.report import _runs_line

    rows = [{"seconds": 2.0}, {"seconds": 3.5}, {"status": "weights unavailable"}]
    assert _runs_line({"rows": rows, "wall_seconds": 9.0}) == "3 runs in 9 s"
    line = _runs_line({"rows": rows, "wall_seconds": 1.0, "reused_rows": 3})
    assert line.startswith("3 runs, 3 of them") and "6 s of reconstruction" in line


def test_quality_headline_compares_a_learned_method_with_poisson_on_all_four_metrics():
    learned = _row("c2r3d+refine", "clean", 0.7, learned=True)
    learned.update(cd_l1=0.005, nc=0.85, iou=0.9, watertight=True)
    poisson = _row("poisson", "clean", 0.6)
    poisson.update(watertight=False)
    text = report.headline({"rows": [learned, poisson], "by_group": summarise([learned, poisson], "group")})
    assert "**c2r3d+refine vs poisson**, same 1 inputs" in text
    assert "cd_l1 0.005 vs 0.01 (lower on 1/1)" in text
    assert "f@1% 0.7 vs 0.6 (higher on 1/1)" in text
    assert "nc 0.85 vs 0.9 (higher on 0/1)" in text and "iou 0.9 vs 0.8 (higher on 1/1)" in text
    assert "watertight 1 vs 0 of 1" in text


def test_a_quality_variant_gets_its_own_title_and_says_its_refine_and_views(tmp_path: Path):
    data = _quality_fixture()
    data["config"].update(refine=["auto"], views=[None, 1], default_views=4)
    r = report.Result("quality_default", tmp_path / "quality_default.json", data, "full", {})
    section = report.render_quality(r, tmp_path)
    assert section.title.startswith("Quality with the product's defaults")
    assert (
        "Refine modes auto" in section.body
        and "views of the learned methods: default, 1 (default = 4" in section.body
    )
