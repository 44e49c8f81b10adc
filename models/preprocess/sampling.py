"""Resampling: farthest-point sampling and voxel-grid downsampling, both returning indices."""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int

from models.errors import InvalidInput


def farthest_point_sample(
    points: Float[np.ndarray, "N 3"], n: int, seed: int = 0, *, start: int | None = None
) -> Int[np.ndarray, " n"]:
    """Indices of ``n`` points chosen greedily, each the farthest from those already chosen.

    points: (N, 3). Returns (min(n, N),) int64 in selection order; the first index is ``start``
    when given, else drawn from ``seed``, so results are deterministic. O(n * N) time with
    vectorised float32 updates (N = 100k, n = 2048 takes well under a second on one core).
    """
    p = np.ascontiguousarray(points, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {p.shape}")
    if n < 0:
        raise InvalidInput(f"n must be >= 0, got {n}", code="invalid_option")
    total = len(p)
    n = min(n, total)
    out = np.empty(n, dtype=np.int64)
    if n == 0:
        return out
    # one coordinate array per axis keeps every update a contiguous stream
    x, y, z = (np.ascontiguousarray(p[:, i]) for i in range(3))
    best = np.full(total, np.inf, dtype=np.float32)
    d = np.empty(total, dtype=np.float32)
    t = np.empty(total, dtype=np.float32)
    current = int(np.random.default_rng(seed).integers(total)) if start is None else int(start)
    for i in range(n):
        out[i] = current
        np.subtract(x, x[current], out=d)
        np.multiply(d, d, out=d)
        np.subtract(y, y[current], out=t)
        np.multiply(t, t, out=t)
        d += t
        np.subtract(z, z[current], out=t)
        np.multiply(t, t, out=t)
        d += t
        np.minimum(best, d, out=best)
        current = int(np.argmax(best))
    return out


def voxel_downsample(points: Float[np.ndarray, "N 3"], voxel_size: float) -> Int[np.ndarray, " M"]:
    """One point per occupied voxel of a grid ``voxel_size`` wide (in the points' units): the
    point nearest the centroid of its voxel, so the output is a subset of the input.

    Returns (M,) int64 indices, sorted ascending.
    """
    if not voxel_size > 0:
        raise InvalidInput(f"voxel_size must be > 0, got {voxel_size}", code="invalid_option")
    p = np.asarray(points, dtype=np.float64)
    if len(p) == 0:
        return np.empty(0, dtype=np.int64)
    keys = np.floor((p - p.min(axis=0)) / voxel_size).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    centroid = np.stack([np.bincount(inverse, weights=p[:, i]) for i in range(3)], axis=1) / counts[:, None]
    dist = ((p - centroid[inverse]) ** 2).sum(axis=1)
    order = np.lexsort((dist, inverse))  # by voxel, nearest first
    first_in_voxel = np.ones(len(order), dtype=bool)
    first_in_voxel[1:] = inverse[order[1:]] != inverse[order[:-1]]
    return np.sort(order[first_in_voxel]).astype(np.int64)
