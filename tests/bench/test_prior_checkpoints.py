"""bench.prior_checkpoints: each candidate step against the shipped release, resumable, published."""

from __future__ import annotations

import json

import pytest
import torch

from bench.prior_checkpoints import measure, publish
from models.nets.weights import GRID_RELEASES
from models.train.grid_prior import snapshot_path


def fake_run(run_dir, step):
    """A run folder whose only snapshot at ``step`` holds the shipped solid release's weights."""
    record = json.loads((GRID_RELEASES["solid"] / "grid_prior.json").read_text())
    state = torch.load(GRID_RELEASES["solid"] / "grid_prior.pt", weights_only=True)
    snapshot_path(run_dir, step).parent.mkdir(parents=True)
    torch.save(
        {"model": state, "config": record["config"], "step": step, "val": {"iou": 0.5}},
        snapshot_path(run_dir, step),
    )
    log = {"step": step, "seconds": 1.0, "train_examples": 1, "val_examples": 1}
    (run_dir / "log.jsonl").write_text(json.dumps(log) + "\n")


@pytest.mark.slow
def test_a_step_is_measured_beside_the_shipped_release_on_val_inputs_and_the_carton(tmp_path):
    run = tmp_path / "run"
    fake_run(run, 250)
    rows_file = tmp_path / "rows.jsonl"
    measure(run, [250], 0.0, (0, 1), rows_file, quick=True, cache=tmp_path / "cache")
    rows = [json.loads(line) for line in rows_file.read_text().splitlines()]
    assert sorted({r["candidate"] for r in rows}) == ["shipped", "step 250"]
    assert len(rows) == 6  # per candidate: the carton and one thin-walled and one solid val input
    measure(run, [250], 0.0, (0, 1), rows_file, quick=True, cache=tmp_path / "cache")
    assert len(rows_file.read_text().splitlines()) == 6  # resumed: nothing measured twice
    by_candidate = {}
    for row in rows:
        by_candidate.setdefault(row["candidate"], []).append(row)
    # the same weights give the same meshes: the bench compares weights, nothing else
    for shipped, step in zip(by_candidate["shipped"], by_candidate["step 250"], strict=True):
        assert shipped["case"] == step["case"]
        key = "volume_cm3" if shipped["group"] == "carton" else "iou"
        assert shipped[key] == pytest.approx(step[key], rel=1e-3)
    result = publish(rows, run, 0.0, tmp_path / "out.json", tmp_path / "out.md")
    assert len(result["carton"]) == 2 and all(r["watertight"] for r in result["carton"])
    doc = (tmp_path / "out.md").read_text()
    assert "grid-prior-solid step 250 |" in doc and "grid-prior-solid shipped |" in doc
