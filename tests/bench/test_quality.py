"""bench.quality: one real (input, method) run through the pipeline, and the summaries."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import trimesh

from bench.quality import Case, QualityConfig, parse_shard, run_case, summarise
from models.structures import Mesh, PointCloud


def _recording_run_case(seen: list, *fields: str):
    """A stand-in for ``bench.quality.run_case`` that appends the named arguments of each call to
    ``seen`` and returns the row ``run_case`` would label, without measuring anything.
    """
    import bench.quality as quality

    def fake_run_case(case, method, config, refine="off", views=None, anchor="auto", sight="auto"):
        args = {"method": method, "refine": refine, "views": views, "anchor": anchor, "sight": sight}
        seen.append(tuple(args[f] for f in fields))
        return {"case": case.name, "group": case.group, "family": case.family,
                "method": quality.row_label(method, refine, views, anchor, sight), "status": "failed: not_measured"}  # fmt: skip

    return fake_run_case


def test_run_case_poisson_on_sphere_scan_has_iou_above_0_9():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=50.0)
    points, _ = trimesh.sample.sample_surface(sphere, 3000, seed=0)
    case = Case(
        "sphere",
        "primitives",
        "sphere",
        PointCloud(points=points.astype(np.float32), units="mm"),
        Mesh.from_trimesh(sphere),
    )
    row = run_case(case, "poisson", QualityConfig(resolution=64, metric_points=5000))
    assert row["status"] == "ok"
    assert row["iou"] > 0.9
    # millimetres are known units, so the metric F-scores exist (a 100 mm sphere: 1 cm is loose)
    assert row["f@1cm"] > 0.9
    assert row["used_points"] == 3000 and row["learned"] is False


def test_summarise_means_only_over_rows_that_produced_a_mesh():
    rows = [
        {"group": "g", "family": "f", "method": "m", "status": "ok", "f@1%": 0.2, "seconds": 1.0},
        {"group": "g", "family": "f", "method": "m", "status": "ok", "f@1%": 0.4, "seconds": 3.0},
        {"group": "g", "family": "f", "method": "m", "status": "failed: empty_mesh"},
        {"group": "g", "family": "f", "method": "net", "status": "weights unavailable"},
    ]
    s = summarise(rows, "group")["g"]
    assert s["m"]["ok"] == 2 and s["m"]["runs"] == 3
    assert abs(s["m"]["f@1%"] - 0.3) < 1e-12 and s["m"]["seconds"] == 2.0
    assert s["m"]["status"] == "failed: empty_mesh"
    assert s["net"] == {"runs": 1, "ok": 0, "status": "weights unavailable"}


def test_main_tiny_run_writes_json_and_bar_chart(tmp_path):
    from bench.quality import main

    out, figures = tmp_path / "quality.json", tmp_path / "figures"
    result = main(
        ["--parts", "0", "--presets", "clean", "--methods", "poisson", "--no-samples", "--resolution", "32",
         "--metric-points", "2000", "--device", "cpu", "--out", str(out), "--figures", str(figures),
         "--cache", str(tmp_path / "cache")]
    )  # fmt: skip
    saved = json.loads(out.read_text())
    assert saved["rows"] == json.loads(json.dumps(result["rows"]))
    assert [r["method"] for r in saved["rows"]] == ["poisson"] and saved["rows"][0]["status"] == "ok"
    assert saved["machine"]["cpu"] and saved["commit"] and saved["mode"] == "full"
    assert set(saved["by_group"]) == {"clean"} and set(saved["by_family"]) == {"plate"}
    assert (figures / "quality_bars.png").read_bytes()[:4] == b"\x89PNG"


def test_shards_fill_the_cache_and_the_last_run_only_publishes(tmp_path, monkeypatch):
    import bench.quality as quality

    calls = []
    real_run_case = quality.run_case

    def counting_run_case(case, method, config, *args):
        calls.append((case.name, method))
        return real_run_case(case, method, config, *args)

    monkeypatch.setattr(quality, "run_case", counting_run_case)
    common = ["--parts", "0,1", "--presets", "clean", "--methods", "poisson", "--no-samples",
              "--resolution", "32", "--metric-points", "2000", "--device", "cpu",
              "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "q.json"),
              "--figures", str(tmp_path / "figures")]  # fmt: skip
    first = quality.main([*common, "--shard", "0/2"])
    second = quality.main([*common, "--shard", "1/2"])
    assert [r["case"] for r in first["rows"]] == ["00 plate"]
    assert [r["case"] for r in second["rows"]] == ["01 l_bracket"]
    assert not (tmp_path / "q.json").exists()  # shards publish nothing
    assert len(calls) == 2
    final = quality.main(common)
    assert len(calls) == 2 and final["reused_rows"] == 2  # nothing measured twice
    assert [r["case"] for r in final["rows"]] == ["00 plate", "01 l_bracket"]
    assert json.loads((tmp_path / "q.json").read_text())["rows"][0]["iou"] == first["rows"][0]["iou"]
    # other settings are other keys: a different resolution measures again
    quality.main([*common[:-6], "--resolution", "24", *common[-6:]])
    assert len(calls) == 4
    quality.main([*common, "--fresh"])
    assert len(calls) == 6


def test_row_cache_skips_a_torn_last_line(tmp_path):
    from bench.quality import RowCache

    config = QualityConfig(resolution=32)
    case = Case("c", "g", "f", PointCloud(points=np.zeros((3, 3), np.float32)), None)
    cache = RowCache(tmp_path, config)
    cache.put(case, "poisson", {"status": "ok", "iou": 0.5})
    with (tmp_path / "rows.jsonl").open("a") as f:
        f.write('{"key": "torn')
    reread = RowCache(tmp_path, config)
    assert reread.get(case, "poisson") == {"status": "ok", "iou": 0.5}
    assert RowCache(tmp_path, QualityConfig(resolution=64)).get(case, "poisson") is None


def test_refine_modes_add_labelled_rows_for_every_method(tmp_path):
    from bench.quality import main

    result = main(
        ["--parts", "0", "--presets", "clean", "--methods", "alpha", "--no-samples", "--resolution", "32",
         "--metric-points", "2000", "--refine", "off,observed", "--cache", str(tmp_path / "cache"),
         "--out", str(tmp_path / "q.json"), "--figures", str(tmp_path / "figures")]
    )  # fmt: skip
    assert [r["method"] for r in result["rows"]] == ["alpha", "alpha+refine"]
    assert all(r["status"] == "ok" for r in result["rows"]) and result["config"]["refine"] == [
        "off",
        "observed",
    ]
    assert set(result["by_group"]["clean"]) == {"alpha", "alpha+refine"}


def test_views_label_rows_of_learned_methods_only_and_reach_the_pipeline(tmp_path, monkeypatch):
    import bench.quality as quality

    seen = []

    fake_run_case = _recording_run_case(seen, "method", "refine", "views")

    monkeypatch.setattr(quality, "run_case", fake_run_case)
    result = quality.main(
        ["--parts", "0", "--presets", "clean", "--methods", "alpha,c2r3d", "--no-samples",
         "--views", "default,4", "--refine", "off,observed", "--cache", str(tmp_path / "cache"),
         "--out", str(tmp_path / "q.json"), "--figures", str(tmp_path / "figures")]
    )  # fmt: skip
    assert [r["method"] for r in result["rows"]] == [
        "alpha", "alpha+refine", "c2r3d", "c2r3d+views4", "c2r3d+refine", "c2r3d+refine+views4",
    ]  # fmt: skip
    assert ("c2r3d", "observed", 4) in seen and ("alpha", "off", None) in seen and len(seen) == 6
    assert result["config"]["views"] == [None, 4]


def test_anchor_modes_label_rows_of_learned_methods_only(tmp_path, monkeypatch):
    import bench.quality as quality

    seen = []

    fake_run_case = _recording_run_case(seen, "method", "anchor")

    monkeypatch.setattr(quality, "run_case", fake_run_case)
    result = quality.main(
        ["--parts", "0", "--presets", "clean", "--methods", "alpha,c2r3d", "--no-samples",
         "--anchor", "auto,off", "--cache", str(tmp_path / "cache"),
         "--out", str(tmp_path / "q.json"), "--figures", str(tmp_path / "figures")]
    )  # fmt: skip
    assert [r["method"] for r in result["rows"]] == ["alpha", "c2r3d", "c2r3d+anchor-off"]
    assert seen == [("alpha", "auto"), ("c2r3d", "auto"), ("c2r3d", "off")]
    assert result["config"]["anchor"] == ["auto", "off"]


def test_sight_modes_label_rows_of_the_chosen_methods_that_take_lines_of_sight(tmp_path, monkeypatch):
    import bench.quality as quality

    seen = []

    fake_run_case = _recording_run_case(seen, "method", "sight")

    monkeypatch.setattr(quality, "run_case", fake_run_case)
    result = quality.main(
        ["--parts", "0", "--presets", "clean", "--methods", "poisson,implicit-hoppe,poisson-hull", "--no-samples",
         "--sight-lines", "auto,off", "--sight-methods", "implicit-hoppe", "--cache", str(tmp_path / "cache"),
         "--out", str(tmp_path / "q.json"), "--figures", str(tmp_path / "figures")]
    )  # fmt: skip
    assert [r["method"] for r in result["rows"]] == [
        "poisson", "implicit-hoppe", "implicit-hoppe+sight-off", "poisson-hull"
    ]  # fmt: skip
    assert seen[2] == ("implicit-hoppe", "off") and result["config"]["sight_lines"] == ["auto", "off"]


def test_run_case_passes_views_to_the_pipeline(monkeypatch):
    import models.reconstruct as entry
    from bench.quality import run_case
    from models.errors import InvalidInput

    got = {}

    def fake_reconstruct(cloud, options):
        got["views"] = options.views
        got["anchor"] = options.anchor
        raise InvalidInput("stop here", code="invalid_option")

    monkeypatch.setattr(entry, "reconstruct", fake_reconstruct)
    case = Case("c", "g", "f", PointCloud(points=np.zeros((30, 3), np.float32)), None)
    row = run_case(case, "poisson", QualityConfig(resolution=32), "off", 3)
    assert (
        got == {"views": 3, "anchor": "auto"}
        and row["method"] == "poisson+views3"
        and row["status"] == "failed: invalid_option"
    )


def test_refine_auto_rows_are_labelled_by_the_mode_that_ran(tmp_path, monkeypatch):
    import bench.quality as quality

    seen = []

    fake_run_case = _recording_run_case(seen, "method", "refine")

    monkeypatch.setattr(quality, "run_case", fake_run_case)
    result = quality.main(
        ["--parts", "0", "--presets", "clean", "--methods", "alpha,c2r3d", "--no-samples", "--refine", "auto",
         "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "q.json"), "--figures", str(tmp_path / "f")]
    )  # fmt: skip
    assert [r["method"] for r in result["rows"]] == ["alpha", "c2r3d+refine"]
    assert seen == [("alpha", "auto"), ("c2r3d", "auto")]
    from models.nets.occupancy_method import InferenceConfig

    assert result["config"]["default_views"] == InferenceConfig().views


def test_shard_option_is_parsed_and_bad_values_are_usage_errors():
    parser = argparse.ArgumentParser()
    assert parse_shard(parser, None) == (0, 1)
    assert parse_shard(parser, "1/3") == (1, 3)
    for bad in ("3/2", "1", "a/b", "-1/2"):
        with pytest.raises(SystemExit) as exit_info:
            parse_shard(parser, bad)
        assert exit_info.value.code == 2
