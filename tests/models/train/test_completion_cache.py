"""The occupancy training's completion cache: stage-1 outputs written once, shared by runs."""

from __future__ import annotations

import json


def test_training_with_completion_share_fills_and_reuses_the_completion_cache(tmp_path):
    from models.train.occupancy import TrainConfig, train

    def run(name: str, steps: int):
        cfg = TrainConfig(
            config="tiny", run=tmp_path / name, steps=steps, batch_size=2, queries=64, source="primitives",
            train_seeds=(0, 2), val_parts=1, val_queries=256, val_every=100, log_every=1, workers=0,
            threads=1, bf16=False, partial_share=1.0, completion_share=1.0,
            completion_cache=tmp_path / "completions",
        )  # fmt: skip
        train(cfg)
        return sorted(p.name for p in (tmp_path / "completions").glob("*.npy"))

    first = run("a", 2)
    # two primitive parts, a few scans each: every completed scan has one file, none torn
    assert 1 <= len(first) <= 8 and not list((tmp_path / "completions").glob("*.tmp*"))
    saved = json.loads((tmp_path / "a" / "config.json").read_text())["train"]
    assert saved["completion_cache"] == str(tmp_path / "completions")
    # a second run over the same parts finds them: the cache only grows by scans not seen before
    second = run("b", 3)
    assert set(first) <= set(second)
