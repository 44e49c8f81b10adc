"""k-nearest-neighbour search on 3-D points.

pykdtree with float32 input is the fastest option measured on the CPU (see ../shared/NOTES.md:
100k queries at k=16 in 0.13 s); queries are answered in chunks so that the (M, k) output and
pykdtree's scratch memory stay bounded for millions of queries.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtyping import Float
from pykdtree.kdtree import KDTree

#: queries answered per pykdtree call; bounds the transient memory at ~ chunk * k * 12 bytes
DEFAULT_CHUNK = 262_144


class KnnResult(NamedTuple):
    """Result of a k-nearest-neighbour query.

    dists: (M, k) float32 Euclidean distances, ascending along axis 1
    idx: (M, k) int64 indices into the support points
    """

    dists: np.ndarray
    idx: np.ndarray


def _as_points(name: str, a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float32)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must be (N, 3), got {a.shape}")
    return a


class KnnIndex:
    """A kd-tree over ``support: (N, 3)`` that answers repeated queries without rebuilding."""

    def __init__(self, support: Float[np.ndarray, "N 3"], leafsize: int = 16):
        self.support = _as_points("support", support)
        if len(self.support) == 0:
            raise ValueError("support must hold at least one point")
        self._tree = KDTree(self.support, leafsize=leafsize)

    def __len__(self) -> int:
        return len(self.support)

    def query(self, query: Float[np.ndarray, "M 3"], k: int, chunk: int = DEFAULT_CHUNK) -> KnnResult:
        """The ``k`` nearest support points of every query point; ``k`` must be <= N."""
        q = _as_points("query", query)
        if not 1 <= k <= len(self.support):
            raise ValueError(f"k must be in [1, {len(self.support)}], got {k}")
        m = len(q)
        dists = np.empty((m, k), dtype=np.float32)
        idx = np.empty((m, k), dtype=np.int64)
        for start in range(0, m, chunk):
            stop = min(start + chunk, m)
            d, i = self._tree.query(q[start:stop], k=k)
            # pykdtree returns (M,) arrays for k == 1
            dists[start:stop] = np.asarray(d, dtype=np.float32).reshape(stop - start, k)
            idx[start:stop] = np.asarray(i).reshape(stop - start, k)
        return KnnResult(dists, idx)


def knn(
    query: Float[np.ndarray, "M 3"],
    support: Float[np.ndarray, "N 3"],
    k: int,
    chunk: int = DEFAULT_CHUNK,
) -> KnnResult:
    """The ``k`` nearest ``support`` points of every ``query`` point.

    query: (M, 3), support: (N, 3), any float dtype (searched in float32).
    Returns ``KnnResult(dists (M, k) float32 Euclidean, idx (M, k) int64)``, nearest first.
    Raises ValueError for bad shapes or ``k`` outside [1, N].
    """
    return KnnIndex(support).query(query, k, chunk=chunk)


def knn_brute_force(query: Float[np.ndarray, "M 3"], support: Float[np.ndarray, "N 3"], k: int) -> KnnResult:
    """O(M*N) reference implementation for tests only (float64 distances, stable ties)."""
    q = np.asarray(query, dtype=np.float64)
    s = np.asarray(support, dtype=np.float64)
    d2 = ((q[:, None, :] - s[None, :, :]) ** 2).sum(-1)
    idx = np.argsort(d2, axis=1, kind="stable")[:, :k]
    dists = np.sqrt(np.take_along_axis(d2, idx, axis=1))
    return KnnResult(dists.astype(np.float32), idx.astype(np.int64))


__all__ = ["KnnIndex", "KnnResult", "knn", "knn_brute_force"]
