"""Shared fixtures: a tiny network config, its untrained weights on disk, and a batch of random
clouds with their graphs.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from models.nets.config import get_net_config
from models.nets.graph import build_encoder_graph, collate_graphs, query_neighbours


def sphere_points(n: int, seed: int) -> np.ndarray:
    p = np.random.default_rng(seed).normal(size=(n, 3)).astype(np.float32)
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def make_inputs(cfg, b: int = 2, n: int = 256, q: int = 64, seed: int = 0):
    """Points (B, N, 3), graph, queries (B, Q, 3), query neighbours (B, Q, k) as tensors."""
    rng = np.random.default_rng(seed)
    pts, graphs, qs, qn = [], [], [], []
    for i in range(b):
        p = sphere_points(n, seed + i)
        g, enc = build_encoder_graph(p, cfg)
        qq = rng.uniform(-1, 1, (q, 3)).astype(np.float32)
        pts.append(p)
        graphs.append(g)
        qs.append(qq)
        qn.append(query_neighbours(enc, qq, cfg.decoder_k))
    t = torch.from_numpy
    return t(np.stack(pts)), collate_graphs(graphs), t(np.stack(qs)), t(np.stack(qn))


@pytest.fixture
def tiny():
    return get_net_config("tiny")


@pytest.fixture
def tiny_weights(tmp_path):
    """An untrained ``tiny`` occupancy network saved as a checkpoint directory (network cache
    cleared before and after).
    """
    from models.checkpoints import save_weights
    from models.nets.occupancy import OccupancyNetwork
    from models.nets.occupancy_method import clear_network_cache

    torch.manual_seed(0)
    cfg = get_net_config("tiny")
    save_weights(OccupancyNetwork(cfg), cfg, tmp_path)
    clear_network_cache()
    yield tmp_path
    clear_network_cache()
