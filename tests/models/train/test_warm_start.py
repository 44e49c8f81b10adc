"""Warm starts of the occupancy training read the offset scale the weights were trained with."""

from __future__ import annotations

import json

from models.train.occupancy import warm_start_offset_scale


def test_warm_start_offset_scale_reads_the_export_sidecar(tmp_path):
    (tmp_path / "occupancy.json").write_text(json.dumps({"net_config": {"offset_scale": 10.0}}))
    assert warm_start_offset_scale(tmp_path / "occupancy.pt") == 10.0


def test_warm_start_offset_scale_reads_a_runs_config(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"net": {"offset_scale": 4.0}}))
    assert warm_start_offset_scale(tmp_path / "last.pt") == 4.0


def test_warm_start_offset_scale_is_one_for_weights_from_before_the_option(tmp_path):
    (tmp_path / "occupancy.json").write_text(json.dumps({"net_config": {"widths": [8]}}))
    assert warm_start_offset_scale(tmp_path / "occupancy.pt") == 1.0
    assert warm_start_offset_scale(tmp_path / "elsewhere" / "weights.pt") == 1.0


def _run(tmp_path, name: str, steps_override: int = 2, **kw):
    import torch

    from models.train.occupancy import TrainConfig, train

    cfg = TrainConfig(
        config="tiny", run=tmp_path / name, steps=steps_override, batch_size=1, queries=64, source="primitives",
        val_parts=1, val_queries=256, val_every=2, log_every=1, workers=0, threads=1, bf16=False,
        partial_share=0.0, **kw,
    )  # fmt: skip
    train(cfg)
    return torch.load(cfg.run / "last.pt", weights_only=False)


def test_training_resumes_from_last_checkpoint(tmp_path):
    first = _run(tmp_path, "run")
    assert first["step"] == 2
    again = _run(tmp_path, "run", steps_override=4)
    assert again["step"] == 4
    lines = [json.loads(x) for x in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert [e["step"] for e in lines if e["kind"] == "train"] == [1, 2, 3, 4]


def test_ablation_warm_start_drops_only_the_removed_modules(tmp_path):
    import torch

    full = _run(tmp_path, "full")
    torch.save(full["model"], tmp_path / "full.pt")
    for flag, gone in (("no_dc", ".dc."), ("no_lsa", ".lsa."), ("no_ba", "decoder.u.")):
        ck = _run(tmp_path, flag, ablate=flag, init_from=tmp_path / "full.pt")
        assert not any(gone in k for k in ck["model"]), flag
        assert any(gone in k for k in full["model"]), flag
        # what both share was loaded from the full weights: two Adam steps of 1e-3 away
        shared = [k for k in ck["model"] if k.startswith("encoder.stem.fc")]
        assert shared and all(torch.allclose(ck["model"][k], full["model"][k], atol=0.05) for k in shared)


def test_unknown_ablation_is_refused():
    import pytest

    from models.nets.config import get_net_config
    from models.train.occupancy import with_ablations

    with pytest.raises(ValueError, match="no_gate"):
        with_ablations(get_net_config("tiny"), "no_dc,no_gate")
    assert with_ablations(get_net_config("tiny"), "no_dc, no_ba").no_ba
