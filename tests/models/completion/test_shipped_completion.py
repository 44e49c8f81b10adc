"""The shipped completion weights beat the partial scan itself on held-out synthetic parts.

Parts come from the TEST split's seed range (``models.data.generate.part_of("test", i)``), never
seen in training, scanned here on the fly; nothing outside the repository is read.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from models.checkpoints import DEFAULT_CHECKPOINT_DIR
from models.completion.complete import CompletionOptions, chamfer, complete
from models.completion.data import pair_from_mesh
from models.data.generate import part_of
from models.data.parts import make_part
from models.nets.completion import CompletionNetwork, load_completion

PRESETS = ("single-view", "tripod-2-views")


@pytest.fixture(scope="module")
def pairs():
    out = []
    for i in range(5):
        family, seed = part_of("test", i)
        mesh = make_part(family, seed)
        for k, preset in enumerate(PRESETS):
            out.append(pair_from_mesh(mesh, preset, seed=seed * 10 + k, n_complete=4096))
    return out


def _mean_cd(model, pairs) -> tuple[float, float]:
    done, raw = [], []
    for partial, gt in pairs:
        done.append(chamfer(complete(model, partial).points, gt)["cd_l1"])
        raw.append(chamfer(partial, gt)["cd_l1"])
    return float(np.mean(done)), float(np.mean(raw))


def test_shipped_completion_weights_reduce_chamfer_to_complete_part(pairs):
    model, _ = load_completion(DEFAULT_CHECKPOINT_DIR)
    completed, partial = _mean_cd(model, pairs)
    assert completed < 0.9 * partial, (completed, partial)


def test_random_completion_weights_do_not_reduce_chamfer(pairs):
    # the same criterion fails for an untrained network: the test above measures training
    torch.manual_seed(0)
    completed, partial = _mean_cd(CompletionNetwork().eval(), pairs)
    assert not completed < 0.9 * partial, (completed, partial)


@pytest.fixture(scope="module")
def noisy_pairs():
    out = []
    for i in range(4):
        family, seed = part_of("test", i)
        out.append(pair_from_mesh(make_part(family, seed), "noisy", seed=seed * 10 + 2, n_complete=4096))
    return out


def test_outlier_filter_makes_shipped_completion_beat_noisy_partial_scans(noisy_pairs):
    # FPS keeps every outlier that survives ``clean``; without the filter they become seeds and the
    # completion was worse than the noisy scan itself (docs/completion.md)
    model, _ = load_completion(DEFAULT_CHECKPOINT_DIR)
    filtered, partial = _mean_cd(model, noisy_pairs)
    unfiltered = float(
        np.mean(
            [
                chamfer(complete(model, p, CompletionOptions(outlier_factor=None)).points, gt)["cd_l1"]
                for p, gt in noisy_pairs
            ]
        )
    )
    assert filtered < 0.9 * unfiltered, (filtered, unfiltered)
    assert filtered < partial, (filtered, partial)
