"""bench.scene_scale: the chunked synthetic cell, the fitted slopes and the published tables."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import bench.scene_scale as scene_scale


def test_synthetic_cell_has_the_asked_size_half_floor_and_the_same_points_per_chunking(monkeypatch):
    cloud, n_floor = scene_scale.synthetic_cell(25_001)
    assert len(cloud) == 25_001 and n_floor == 12_500 and cloud.points.dtype == np.float32
    # the floor points lie on z = 0 (2 mm noise), the boxes stand above it
    assert np.abs(cloud.points[:n_floor, 2]).max() < 0.02
    assert np.median(cloud.points[n_floor:, 2]) > 0.1
    # the chunk size bounds memory only: any chunking gives the same layout (same boxes, same split)
    monkeypatch.setattr(scene_scale, "CELL_CHUNK", 25_001)
    whole, _ = scene_scale.synthetic_cell(25_001)
    monkeypatch.setattr(scene_scale, "CELL_CHUNK", 1000)
    chunked, _ = scene_scale.synthetic_cell(25_001)
    assert whole.points.shape == chunked.points.shape
    assert abs(float(whole.points[:, 2].mean()) - float(chunked.points[:, 2].mean())) < 0.05


def _scan_row(n: int, seconds: float, peak: float) -> dict:
    return {"points": n, "seconds": seconds, "peak_rss": peak, "rss_before": 100.0}


def test_summarise_fits_slopes_over_every_size_and_from_five_million_up():
    sizes = [1e6, 2e6, 5e6, 1e7, 5e7]
    scan = [_scan_row(int(n), 1e-6 * n, 100.0 + 10.0 * n) for n in sizes]
    scan.append({"scan": 1e8, "error": "MemoryError"})  # a failed size is left out of the fit
    summary = scene_scale.summarise(scan, [], [])
    assert summary["scan_points_max"] == 50_000_000
    assert abs(summary["scan_seconds_slope"] - 1.0) < 1e-9
    assert abs(summary["scan_working_slope"] - 1.0) < 1e-9
    assert abs(summary["scan_from_5M_seconds_slope"] - 1.0) < 1e-9
    assert summary["tiling_seconds_slope"] is None and summary["separation_count_right"] == "0/0"


def _result() -> dict:
    started = {"machine": {"cpu": "cpu", "cores": 2, "gpu": None}, "commit": "abc", "load_average": [1, 1, 1]}
    rod = {
        "length_mm": 150.0,
        "tiles": 3,
        "occupied_tiles": 3,
        "seconds": 1.0,
        "peak_rss": 2e8,
        "rss_before": 1e8,
        "faces": 10,
        "watertight": True,
    }
    scan = {
        **_scan_row(1_000_000, 2.0, 5e8),
        "input_bytes": 12e6,
        "objects": 12,
        "floor_removed": 1,
        "true_floor": 1,
    }
    sep = {
        "seed": 0,
        "true_objects": 2,
        "found_objects": 2,
        "count_right": True,
        "purity_min": 1.0,
        "floor_share_left": 0.0,
        "objects": [{"family": "gear", "iou": 0.7, "watertight": True}],
    }
    return {
        "started": started,
        "scan": [scan],
        "tiling": [rod, {**rod, "length_mm": 300.0, "seconds": 2.0}],
        "separation": [sep],
        "summary": scene_scale.summarise([scan], [rod], [sep]),
    }


def test_publish_writes_the_json_and_a_loglog_figure_with_the_fitted_slope(tmp_path: Path, capsys):
    args = type("Args", (), {"quick": True, "out": tmp_path / "scene_scale.json", "figures": tmp_path})()
    scene_scale.publish(_result(), args, scene_scale.plots, scene_scale.markdown)
    written = json.loads((tmp_path / "scene_scale.json").read_text())
    assert written["mode"] == "quick" and written["summary"]["iou_mean"] == 0.7
    assert (tmp_path / "scene_scale_loglog.png").stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "| 1,000,000 | 2.0 | 500 |" in printed and "gear 0.70" in printed
