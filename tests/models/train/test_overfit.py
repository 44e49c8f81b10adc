"""Overfitting one part: the network and the training loss can represent a shape exactly."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from models.nets.config import get_net_config
from models.nets.occupancy import OccupancyNetwork
from models.train.data import OVERFIT_SAMPLES, collate, make_sample, primitive_part, with_query_pool
from models.train.occupancy import iou_from_logits

MAX_STEPS = 600


@pytest.mark.slow
# ~1 min on a quiet 2-core machine, 9 min when it is heavily shared: bounded, but not by the default
@pytest.mark.timeout(1500)
def test_overfit_single_part_reaches_iou_095():
    torch.manual_seed(0)
    torch.set_num_threads(2)
    cfg = get_net_config("overfit")
    part = with_query_pool(primitive_part(11, n_surface=8000), seed=0)
    train_cfg = OVERFIT_SAMPLES
    eval_cfg = replace(train_cfg, queries=8000, near_share=0.0)
    eval_batch = collate([make_sample(part, cfg, eval_cfg, np.random.default_rng(99))])
    net = OccupancyNetwork(cfg)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, MAX_STEPS, eta_min=1e-3)
    rng = np.random.default_rng(0)
    batches = [collate([make_sample(part, cfg, train_cfg, rng)]) for _ in range(16)]
    iou, step = 0.0, 0
    while step < MAX_STEPS:
        b = batches[step % len(batches)]
        net.train()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(
            net(b.points, b.graph, b.queries, b.query_idx), b.labels
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        step += 1
        if step % 50 == 0:
            net.eval()
            with torch.no_grad():
                e = eval_batch
                iou = iou_from_logits(net(e.points, e.graph, e.queries, e.query_idx), e.labels)
            if iou >= 0.95:
                break
    print(f"overfit: IoU {iou:.3f} after {step} steps")
    assert iou >= 0.95, f"IoU {iou:.3f} after {step} steps"
