"""The weights in models/weights/ are the trained ones: they reconstruct a synthetic test part
far better than the same architecture untrained (so the test fails if the weights are wrong).
"""

import numpy as np
import pytest
import torch

from models.checkpoints import DEFAULT_CHECKPOINT_DIR, load_networks
from models.nets.occupancy import OccupancyNetwork
from models.nets.occupancy_method import NetworkOccupancy, iso_level, resample
from models.train.data import inside_mesh

#: IoU on uniform queries of the part's padded box that the shipped weights must exceed.
#: Measured at export (session 3, runs/s3-full, iso-level 0.40): 0.402; the ablations 0.419
#: (no_dc), 0.376 (no_lsa), 0.390 (no_ba); earlier weights 0.390 (step 2500 of runs/occ-glob) and
#: 0.413 (step 1050). The untrained network gives 0.187 for torch seeds 0, 1 and 2 (it calls
#: everything inside: IoU = the part's share of the box). 0.3 sits between the two with a margin
#: on both sides.
SHIPPED_MIN_IOU = 0.3


def _test_part():
    from models.data.parts import make_part
    from models.data.scanner import scan_mesh_detailed

    # a test-split seed (models.data.generate: test seeds start at 3_000_000), never trained on
    mesh = make_part("flange", 3_000_003)
    scan = scan_mesh_detailed(mesh, "tripod-2-views", 7)
    pts = np.asarray(scan.cloud.points, np.float64)[~scan.is_floor]
    return mesh, pts


def _iou(net, mesh, pts, n_points, level):
    c = pts.mean(0)
    r = np.linalg.norm(pts - c, axis=1).max()
    p = ((pts - c) / r).astype(np.float32)
    v = (np.asarray(mesh.vertices) - c) / r
    rng = np.random.default_rng(0)
    lo, hi = v.min(0) - 0.05, v.max(0) + 0.05
    q = rng.uniform(lo, hi, size=(30_000, 3)).astype(np.float32)
    gt = inside_mesh(v, np.asarray(mesh.faces, np.int64), q)
    pred = NetworkOccupancy(net, resample(p, n_points, 0))(q) > level
    union = (pred | gt).sum()
    return float((pred & gt).sum() / union) if union else 0.0


@pytest.fixture(scope="module")
def part():
    return _test_part()


def test_shipped_weights_reconstruct_test_part(part):
    loaded = load_networks(DEFAULT_CHECKPOINT_DIR)
    iou = _iou(loaded.occupancy, *part, loaded.config.input_points, iso_level(loaded))
    assert iou > SHIPPED_MIN_IOU, f"shipped weights: IoU {iou:.3f}"


def test_untrained_network_fails_the_same_bar(part):
    loaded = load_networks(DEFAULT_CHECKPOINT_DIR)
    cfg = loaded.config
    torch.manual_seed(0)
    net = OccupancyNetwork(cfg).eval()
    iou = _iou(net, *part, cfg.input_points, iso_level(loaded))
    assert iou < SHIPPED_MIN_IOU, f"untrained: IoU {iou:.3f}"


@pytest.mark.parametrize("flag", ["no_dc", "no_lsa", "no_ba"])
def test_shipped_ablation_weights_load_with_exactly_their_flag_and_are_trained(part, flag):
    from models.nets.occupancy_method import ABLATION_DIR

    loaded = load_networks(ABLATION_DIR / flag)
    flags = {f for f in ("no_dc", "no_lsa", "no_ba") if getattr(loaded.config, f)}
    assert flags == {flag}
    iou = _iou(loaded.occupancy, *part, loaded.config.input_points, iso_level(loaded))
    assert iou > SHIPPED_MIN_IOU, f"{flag} weights: IoU {iou:.3f}"
