import json

import numpy as np
import pytest
import torch

from models.data.parts import LEGACY_FAMILIES
from models.data.solids import SOLID_FAMILIES
from models.errors import WeightsUnavailable
from models.methods import GridPriorOptions
from models.nets.grid_method import GRID_RECORD, load_grid_prior, reconstruct_grid_prior, save_grid_weights
from models.nets.grid_prior import GRID_CHANNELS, QUERY_TERMS, GridPriorNet, get_grid_config
from models.structures import PointCloud
from models.train.grid_prior import (
    QUERY_MIXES,
    TrainConfig,
    draw_spec,
    example_path,
    export,
    generate,
    load_example,
    make_example,
    prior_part_of,
    snapshot_path,
    train,
)

TINY = get_grid_config("tiny")


@pytest.fixture(scope="module")
def examples(tmp_path_factory):
    folder = tmp_path_factory.mktemp("grid_examples")
    generate(folder, "train", 0, 4, preset="tiny")
    generate(folder, "val", 0, 2, preset="tiny")
    return folder


def test_example_is_the_same_every_time_it_is_made():
    a, spec_a = make_example("train", 3, TINY, queries=500)
    b, spec_b = make_example("train", 3, TINY, queries=500)
    assert spec_a == spec_b
    for key in ("grid", "queries", "terms", "inside"):
        assert np.array_equal(a[key], b[key])


def test_example_holds_the_prepared_scan_and_labelled_queries(examples):
    e = load_example(example_path(examples, "train", 0))
    assert e["grid"].shape == (len(GRID_CHANNELS), 16, 16, 16)
    assert e["queries"].shape == (6000, 3) and e["terms"].shape == (6000, len(QUERY_TERMS))
    assert np.abs(e["queries"].astype(np.float32)).max() <= TINY.half_extent + 1e-3
    assert 0.05 < e["inside"].mean() < 0.8
    # the interior mix in its order: near, uniform, unseen, interior (inside the part only)
    n = {k: int(round(v * 6000)) for k, v in QUERY_MIXES["interior"].items()}
    assert e["inside"][6000 - n["interior"] :].all()


def test_label_blind_mix_draws_the_part_box_inside_and_out():
    e, _ = make_example("train", 0, TINY, queries=6000, query_mix="label_blind")
    n = {k: int(round(v * 6000)) for k, v in QUERY_MIXES["label_blind"].items()}
    uniform = e["inside"][n["near"] : n["near"] + n["uniform"]]
    part_box = e["inside"][6000 - n["part_box"] :]
    # drawn without looking at the labels: both kinds in the part's box, denser inside than the meshing box
    assert 0.0 < part_box.mean() < 1.0 and part_box.mean() > uniform.mean()


def test_half_the_examples_are_solid_parts_and_every_family_is_drawn():
    families = [prior_part_of("train", i)[0] for i in range(2 * len(LEGACY_FAMILIES))]
    assert set(families[0::2]) == set(SOLID_FAMILIES) and set(families[1::2]) == set(LEGACY_FAMILIES)
    seeds = [prior_part_of(split, 5)[1] for split in ("train", "val", "test")]
    assert len(set(seeds)) == 3


def test_specs_span_presets_random_scanners_budgets_and_missing_poses():
    specs = [draw_spec("train", i)[0] for i in range(200)]
    assert {s.scanner for s in specs} >= {"random", "single-view", "noisy"}
    assert any(not s.poses for s in specs) and any(s.poses for s in specs)
    budgets = [s.budget for s in specs]
    assert min(budgets) < 6000 and max(budgets) > 60_000


def test_training_lowers_the_val_loss_and_resumes_from_its_checkpoint(examples, tmp_path):
    run = tmp_path / "run"
    config = TrainConfig(preset="tiny", batch=2, queries=512, steps=10, val_every=10, lr=3e-3)
    train(examples, run, config)
    first = json.loads((run / "log.jsonl").read_text().splitlines()[0])
    train(examples, run, TrainConfig(**{**config.__dict__, "steps": 80}))
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [10, 20, 30, 40, 50, 60, 70, 80]
    assert rows[-1]["val_bce"] < first["val_bce"]
    assert torch.load(run / "last.pt", weights_only=False)["step"] == 80
    assert torch.load(snapshot_path(run, 30), weights_only=False)["step"] == 30


def test_export_ships_the_best_checkpoint_with_its_provenance(examples, tmp_path):
    run = tmp_path / "run"
    train(examples, run, TrainConfig(preset="tiny", batch=2, queries=256, steps=10, val_every=5))
    weights = tmp_path / "weights"
    record = export(run, weights)
    best = torch.load(run / "best.pt", weights_only=False)
    assert record["step"] == best["step"] and record["config"]["resolution"] == 16
    assert record["val"] == best["val"] and "torch" in record["libraries"]
    shipped = load_grid_prior(weights)
    assert shipped.config == TINY
    for key, value in shipped.state_dict().items():
        assert torch.equal(value, best["model"][key])
    assert export(run, tmp_path / "step5", step=5)["step"] == 5


def _hoppe_following_net():
    # a network whose logit is minus the local Hoppe term: it meshes the scan's own surface, so
    # the method's plumbing (rasterise, encode, decode, mesh) is checked independently of training
    net = GridPriorNet(TINY)
    with torch.no_grad():
        for layer in net.head:
            if isinstance(layer, torch.nn.Linear):
                layer.weight.zero_()
                layer.bias.zero_()
        first, second, last = [m for m in net.head if isinstance(m, torch.nn.Linear)]
        hoppe = first.in_features - len(QUERY_TERMS) + QUERY_TERMS.index("hoppe")
        first.weight[0, hoppe] = -1.0  # relu(-hoppe): inside
        first.weight[1, hoppe] = 1.0  # relu(hoppe): outside
        second.weight[0, 0] = 1.0
        second.weight[1, 1] = 1.0
        last.weight[0, 0] = 4.0
        last.weight[0, 1] = -4.0
    return net


def test_method_meshes_the_scan_through_shipped_weights(tmp_path):
    weights = tmp_path / "weights"
    save_grid_weights(_hoppe_following_net(), weights, {"step": 0})
    p = np.random.default_rng(0).normal(size=(4000, 3)).astype(np.float32)
    n = p / np.linalg.norm(p, axis=1, keepdims=True)
    result = reconstruct_grid_prior(
        PointCloud(0.7 * n, normals=n), GridPriorOptions(resolution=64), checkpoint_dir=weights
    )
    r = np.linalg.norm(result.mesh.vertices, axis=1)
    assert abs(np.median(r) - 0.7) < 0.02 and result.report["inference"]["queries"] > 0


def test_missing_or_altered_weights_raise_weights_unavailable(examples, tmp_path):
    with pytest.raises(WeightsUnavailable):
        load_grid_prior(tmp_path / "nothing")
    run = tmp_path / "run"
    train(examples, run, TrainConfig(preset="tiny", batch=2, queries=256, steps=5, val_every=5))
    weights = tmp_path / "weights"
    export(run, weights)
    record = json.loads((weights / GRID_RECORD).read_text())
    record["sha256"] = "0" * 64
    (weights / GRID_RECORD).write_text(json.dumps(record))
    load_grid_prior.cache_clear()
    with pytest.raises(WeightsUnavailable, match="SHA-256"):
        load_grid_prior(weights)
