"""bench.refine_variants: one reconstruction per input, one scored row per variant, Poisson
beside them; a rerun reads the cache instead of reconstructing again.
"""

from __future__ import annotations

import json

import bench.refine_variants as rv

ARGS = ["--quick", "--method", "implicit-hoppe", "--parts", "0", "--device", "cpu"]


def test_every_variant_scores_the_same_reconstruction_and_a_rerun_reuses_it(tmp_path, monkeypatch):
    import models.reconstruct as entry

    calls = []
    original = entry.reconstruct

    def counting(cloud, options, *args, **kwargs):
        calls.append((options.method, options.refine))
        return original(cloud, options, *args, **kwargs)

    monkeypatch.setattr(entry, "reconstruct", counting)
    paths = ["--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "rv.json")]
    result = rv.main(ARGS + paths)
    # one reconstruction for the variants (refine off) and one for the Poisson baseline
    assert calls == [("implicit-hoppe", "off"), ("poisson", "off")]
    methods = [r["method"] for r in result["rows"]]
    assert methods == [*rv.VARIANTS, "poisson"]
    assert all(r["status"] == "ok" and r["watertight"] for r in result["rows"][: len(rv.VARIANTS)])
    off, observed = result["rows"][0], result["rows"][1]
    assert off["reconstruct_seconds"] == observed["reconstruct_seconds"]  # the same mesh
    assert 0 < off["iou"] <= 1 and observed["cd_l1"] > 0
    assert set(result["mean"]) == {*rv.VARIANTS, "poisson"}
    assert json.loads((tmp_path / "rv.json").read_text())["config"]["method"] == "implicit-hoppe"
    assert "| observed+drop |" in rv.markdown(result)

    calls.clear()
    again = rv.main(ARGS + paths)
    assert calls == [] and again["reused_inputs"] == 1
    assert [r["f@1%"] for r in again["rows"]] == [r["f@1%"] for r in result["rows"]]
