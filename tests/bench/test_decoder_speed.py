"""bench.decoder_speed: every setting meshes the same input; float32 pass sizes give one mesh,
more views another one with as many times the queries.
"""

from __future__ import annotations

import json

from bench.decoder_speed import SETTINGS, main, markdown


def test_float32_pass_sizes_give_identical_meshes_and_the_json_is_complete(tmp_path):
    out = tmp_path / "decoder_speed.json"
    result = main(["--parts", "0", "--resolution", "32", "--metric-points", "2000", "--out", str(out)])
    saved = json.loads(out.read_text())
    assert [r["setting"] for r in saved["rows"]] == list(SETTINGS)
    for row in saved["rows"]:
        assert row["queries"] > 0 and row["seconds"] > 0 and 0 < row["iou"] <= 1
        if row["setting"].startswith("fp32") and row["views"] == 1:
            # the pass size only regroups the same float32 arithmetic: the same surface
            assert row["cd_l1_to_first"] == 0.0 and row["iou"] == saved["rows"][0]["iou"]
        elif row["views"] > 1:
            # every view decodes the same grid queries (the coarse-to-fine refinement may differ)
            assert row["cd_l1_to_first"] > 0.0
            assert row["queries"] > 0.5 * row["views"] * saved["rows"][0]["queries"]
    first = next(iter(SETTINGS))
    assert result["summary"][first]["speedup"] == 1.0
    table = markdown(saved)
    assert table.count("\n| ") == len(SETTINGS) + 1  # header + one row per setting
