"""Neighbourhoods of the encoder and decoder, computed OUTSIDE the network with a kd-tree.

A kd-tree is several times cheaper per batch than ``cdist + topk`` on a CPU, so the training
loader and the inference code build these index arrays on the CPU in numpy and hand them to the
network as tensors. The network itself never searches neighbours.

Levels: level 0 are the N input points; block i (1..5) works on level i, whose points are a
subset of level i-1 chosen by farthest-point sampling (``sample_ratios`` of the config; a ratio
of 1.0 keeps the level as it is, no pooling).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
import torch
from jaxtyping import Float, Int
from torch import Tensor

from models.nets.config import NetConfig
from models.ops.knn import KnnIndex
from models.preprocess.sampling import farthest_point_sample


def farthest_point_indices(points: Float[np.ndarray, "N 3"], n: int) -> Int[np.ndarray, " n"]:
    """``n`` indices by farthest-point sampling, starting at the point farthest from the centroid.

    The start depends on the geometry only, not on the order of the rows, so the chosen *set*
    is invariant to a permutation of the input (the encoder's order invariance relies on it).
    """
    p = np.ascontiguousarray(points, dtype=np.float32)
    if len(p) == 0:
        return np.empty(0, dtype=np.int64)
    start = int(np.argmax(((p - p.mean(axis=0)) ** 2).sum(axis=1)))
    return farthest_point_sample(p, n, start=start)


@dataclass(frozen=True)
class LevelGraph:
    """Indices of one level (batched tensors, or unbatched numpy arrays before collation).

    support: (B, M) int64 rows of the previous level kept at this level, or None (no pooling)
    conv_neighbours: (B, M, K) int64 rows of the previous level around each point of this level
    self_neighbours: (B, M, K) int64 rows of this level around each point of this level
        (the local self-attention's neighbourhood; the same array as conv_neighbours when
        there is no pooling)
    """

    support: Tensor | np.ndarray | None
    conv_neighbours: Tensor | np.ndarray
    self_neighbours: Tensor | np.ndarray


@dataclass(frozen=True)
class EncoderGraph:
    """levels[0] serves the stem convolution (no pooling), levels[1..5] the residual blocks."""

    levels: tuple[LevelGraph, ...]

    def to(self, device: torch.device | str) -> EncoderGraph:
        """The graph with every index tensor on ``device`` (a collated graph; numpy ones have no ``to``)."""

        def mv(a):
            return None if a is None else a.to(device, non_blocking=True)

        return EncoderGraph(
            tuple(
                LevelGraph(mv(g.support), mv(g.conv_neighbours), mv(g.self_neighbours)) for g in self.levels
            )
        )


def build_encoder_graph(
    points: Float[np.ndarray, "N 3"], config: NetConfig
) -> tuple[EncoderGraph, np.ndarray]:
    """Neighbourhoods of one cloud for ``config`` (unbatched numpy arrays).

    points: (N, 3) float32, unit sphere. Returns (graph, encoded_points: (M_5, 3) float32,
    the positions of the last level, which the decoder interpolates from).
    """
    p = np.ascontiguousarray(points, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {p.shape}")
    k = config.neighbours
    if len(p) < k:
        raise ValueError(f"need at least {k} points, got {len(p)}")
    index = KnnIndex(p)
    nb = index.query(p, k).idx
    levels = [LevelGraph(None, nb, nb)]
    sizes = config.level_sizes(len(p))
    for m in sizes[1:]:
        if m == len(p):
            levels.append(LevelGraph(None, nb, nb))
            continue
        if m < k:
            raise ValueError(f"level of {m} points is smaller than K={k}; use more input points")
        support = farthest_point_indices(p, m)
        sub = p[support]
        conv_nb = index.query(sub, k).idx
        index = KnnIndex(sub)
        nb = index.query(sub, k).idx
        levels.append(LevelGraph(support, conv_nb, nb))
        p = sub
    return EncoderGraph(tuple(levels)), p


def query_neighbours(
    encoded_points: Float[np.ndarray, "M 3"], queries: Float[np.ndarray, "Q 3"], k: int
) -> Int[np.ndarray, "Q k"]:
    """The ``k`` nearest encoded points of every query: (Q, k) int64."""
    return KnnIndex(encoded_points).query(queries, min(k, len(encoded_points))).idx


def collate_graphs(graphs: list[EncoderGraph]) -> EncoderGraph:
    """Stack unbatched numpy graphs (same config, same N) into one batched tensor graph."""
    levels = []
    for i in range(len(graphs[0].levels)):
        gs = [g.levels[i] for g in graphs]
        support = None
        if gs[0].support is not None:  # one config: every graph pools this level or none does
            support = torch.from_numpy(np.stack([cast(np.ndarray, g.support) for g in gs]))
        conv = torch.from_numpy(np.stack([g.conv_neighbours for g in gs]))
        same = all(g.self_neighbours is g.conv_neighbours for g in gs)
        self_nb = conv if same else torch.from_numpy(np.stack([g.self_neighbours for g in gs]))
        levels.append(LevelGraph(support, conv, self_nb))
    return EncoderGraph(tuple(levels))


__all__ = [
    "EncoderGraph",
    "LevelGraph",
    "build_encoder_graph",
    "collate_graphs",
    "farthest_point_indices",
    "query_neighbours",
]
