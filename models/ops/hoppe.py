"""Hoppe's signed distance to oriented points, smoothed over the nearest neighbours: the
classical field behind ``implicit-hoppe`` and one of the grid prior's decoder inputs.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from models.ops.knn import KnnIndex, KnnResult


def hoppe_distance(
    index: KnnIndex,
    normals: Float[np.ndarray, "N 3"],
    query: Float[np.ndarray, "M 3"],
    k: int,
    h2: float,
) -> tuple[np.ndarray, KnnResult]:
    """(M,) float32 signed distance of ``query`` to the oriented points of ``index`` (its support,
    with ``normals``), negative inside: the mean of ``(q - p_j) . n_j`` over the ``k`` nearest
    points, each weighted ``exp(-(d_j^2 - d_1^2) / h2)`` (relative to the nearest, so the weights
    never underflow far from the points); and the neighbour query, for callers that reuse it.
    """
    q = np.ascontiguousarray(query, dtype=np.float32)
    res = index.query(q, k)
    d2 = res.dists.astype(np.float32) ** 2
    w = np.exp(-(d2 - d2[:, :1]) / h2)
    diff = q[:, None, :] - index.support[res.idx]
    s = np.einsum("mkc,mkc->mk", diff, normals[res.idx])
    return (w * s).sum(axis=1) / w.sum(axis=1), res
