"""bench/completion.py summaries and its section of docs/benchmarks.md, from fixture rows (fast)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bench import completion, report

MACHINE = {"cpu": "Fixture CPU 9000", "cores": 2, "gpu": None, "python": "3.11"}


def _variant(cd: float, points: int) -> dict:
    return {
        "cd_l1": cd,
        "cd_l2": cd**2,
        "points": points,
        "inferred": points // 4,
        "outliers_removed": 3,
        "coverage_estimate": 0.7,
        "noise_estimate": 0.2,
        "passes": 1 if points <= 3000 else 3,
        "seconds": 0.1,
    }


def _completion_row(preset: str, partial: float, fixed: float) -> dict:
    return {
        "part": "test_000000_plate.npz",
        "family": "plate",
        "preset": preset,
        "scan": 0,
        "observed_points": 9000,
        "true_outliers_after_clean": 10,
        "true_outliers_after_filter": 4,
        "inliers_dropped_by_filter": 1,
        "left_outlier_distance_max": 0.03,
        "partial": {"cd_l1": partial, "cd_l2": partial**2},
        "network": {"cd_l1": 0.05, "cd_l2": 0.0025},
        "true_coverage": 0.6,
        "auto_uses_completion": True,
        "unfiltered": _variant(0.06, 3000),
        "fixed": _variant(fixed, 3000),
        "adaptive": _variant(fixed * 0.8, 7000),
    }


def _recon_row(preset: str, method: str, mode: str, cd: float) -> dict:
    return {
        "part": "p",
        "preset": preset,
        "method": method,
        "completion": mode,
        "seconds": 10.0,
        "timings": {"reconstruct": 8.0, "metrics": 2.0, "validate": 0.001, "total": 10.0},
        "chamfer_l1": cd,
        "fscore@0.01": 0.2,
        "normal_consistency": 0.7,
        "iou": 0.4,
        "completion_used": mode != "off",
        "completion_seconds": 0.2 if mode != "off" else None,
    }


def test_summarise_completion_means_per_preset_and_share_better():
    rows = [_completion_row("noisy", 0.03, 0.02), _completion_row("noisy", 0.03, 0.04)]
    (s,) = completion.summarise_completion(rows)
    assert s["preset"] == "noisy" and s["scans"] == 2
    assert s["cd_l1 fixed"] == 0.03 and s["cd_l1 partial"] == 0.03
    assert s["better fixed"] == 0.5 and s["better unfiltered"] == 0.0
    assert s["cd_l2x1e4 partial"] == round(1e4 * 0.03**2, 1)


def test_summarise_density_reports_points_and_chamfer_of_both_modes():
    rows = completion.summarise_density([_completion_row("clean", 0.03, 0.02)])
    by = {r["density"]: r for r in rows}
    assert by["fixed"]["points mean"] == 3000 and by["adaptive"]["points mean"] == 7000
    assert by["adaptive"]["cd_l1"] < by["fixed"]["cd_l1"]


def test_summarise_reconstruction_keeps_failures_and_drops_tiny_stages():
    rows = [
        _recon_row("clean", "c2r3d", "on", 0.03),
        _recon_row("clean", "c2r3d", "on", 0.05),
        {"part": "q", "preset": "clean", "method": "c2r3d", "completion": "on", "error": "ValueError: x"},
        _recon_row("clean", "poisson", "off", 0.02),
    ]
    by = {(r["method"], r["completion"]): r for r in completion.summarise_reconstruction(rows)}
    on = by[("c2r3d", "on")]
    assert on["parts"] == 2 and on["failed"] == 1 and on["chamfer_l1"] == 0.04
    assert on["completion used"] == "2/2" and on["s completion"] == 0.2
    assert "reconstruct 8.00" in on["s per stage"] and "validate" not in on["s per stage"]
    assert by[("poisson", "off")]["completion used"] == "0/1" and by[("poisson", "off")]["parts"] == 1


def test_report_shows_the_per_preset_tables_but_not_the_per_scan_details(tmp_path: Path):
    rows = [_completion_row(p, 0.03, 0.02) for p in completion.PRESETS]
    result = {
        "machine": MACHINE,
        "commit": "abc1234",
        "load_average": [1.0, 1.0, 1.0],
        "mode": "full",
        "convention": "unit sphere",
        "baseline": "the partial scan itself",
        "config": {"parts": 1},
        **completion.split_completion(completion.summarise_completion(rows)),
        "density": completion.summarise_density(rows),
        "reconstruction_per_preset": completion.summarise_reconstruction(
            [_recon_row("clean", "c2r3d", "on", 0.03)]
        ),
        "details": {"completion": rows, "reconstruction": []},
    }
    results = tmp_path / "results"
    results.mkdir()
    (results / "completion.json").write_text(json.dumps(result))
    text = report.build(results, tmp_path / "benchmarks.md", tmp_path / "figures")
    section = text[text.index("## completion") :]
    assert "Fixture CPU 9000" in section and "`abc1234`" in section
    assert (
        "**completion_per_preset**" in section
        and "**density**" in section
        and "**outlier_filter**" in section
    )
    # every table fits the report's 14-column limit (the generic renderer drops the columns past it)
    tables = [v for v in result.values() if isinstance(v, list) and isinstance(v[0], dict)]
    assert len(tables) == 5 and all(len(t[0]) <= 14 for t in tables)
    assert "| tripod-4-views |" in section and "cd_l1 adaptive" in section
    assert "test_000000_plate.npz" not in section  # per-scan rows stay in the JSON
    md = completion.markdown(result)
    assert (
        "Fixed vs adaptive density" in md and "Reconstruction per preset" in md and "Fixture CPU 9000" in md
    )


def test_outlier_check_counts_left_outliers_and_dropped_inliers():
    rng = np.random.default_rng(0)
    surface = rng.uniform(0, 1, size=(2000, 2))
    surface = np.column_stack([surface, np.zeros(2000)]).astype(np.float32)
    far = rng.uniform(2, 3, size=(10, 3)).astype(np.float32)
    near = np.array([[0.5, 0.5, 0.002]], np.float32)  # an outlier on the surface: not separable
    observed = np.concatenate([surface, far, near])
    is_outlier = np.r_[np.zeros(2000, bool), np.ones(11, bool)]
    out = completion.outlier_check(observed, is_outlier, surface)
    assert out["true_outliers_after_clean"] == 11
    assert out["true_outliers_after_filter"] == 1 and out["left_outlier_distance_max"] < 0.01
    assert out["inliers_dropped_by_filter"] < 20


def test_a_quick_run_is_four_parts_without_meshes(tmp_path: Path, monkeypatch):
    seen = {}

    def fake_rows(weights, shards, per_preset):
        seen["shards"] = len(shards)
        return [_completion_row("clean", 0.03, 0.02)]

    shards = tmp_path / "shards"
    shards.mkdir()
    for i in range(6):
        (shards / f"test_{i:06d}_plate.npz").write_bytes(b"")
    monkeypatch.setattr(completion, "completion_rows", fake_rows)
    out = tmp_path / "quick" / "completion.json"
    args = ["--shards", str(shards), "--pairs-per-preset", "8", "--reconstruct", "0", "--out", str(out)]
    result = completion.main([*args, "--figures", str(tmp_path / "fig")])
    assert seen["shards"] == 4 and result["mode"] == "quick" and result["reconstruction_per_preset"] == []
    assert json.loads(out.read_text())["config"]["parts"] == 4
    assert (tmp_path / "fig" / "completion_presets.png").exists()
