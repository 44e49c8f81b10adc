"""Planes in point clouds: least-squares fit and RANSAC (floors, tables, walls)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from jaxtyping import Float


def fit_plane(points: Float[np.ndarray, "N 3"]) -> tuple[np.ndarray, float]:
    """Least-squares plane through (N >= 3) points: (unit normal (3,), d)."""
    p = np.asarray(points, dtype=np.float64)
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[-1]
    return n, -float(n @ c)


def ransac_plane(
    points: Float[np.ndarray, "N 3"],
    threshold: float,
    iterations: int,
    rng: np.random.Generator,
    allowed: Callable[[np.ndarray], bool] = lambda n: True,
) -> tuple[np.ndarray, float, np.ndarray] | None:
    """The plane with the most inliers among ``iterations`` three-point hypotheses whose normal
    passes ``allowed(normal)``, refitted to its inliers: (normal, d, inlier mask) or None.
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3:
        return None
    best, best_count = None, 0
    picks = rng.integers(0, len(p), size=(iterations, 3))
    for a, b, c in picks:
        n = np.cross(p[b] - p[a], p[c] - p[a])
        norm = np.linalg.norm(n)
        if norm == 0:
            continue
        n /= norm
        if not allowed(n):
            continue
        count = int((np.abs(p @ n - n @ p[a]) < threshold).sum())
        if count > best_count:
            best, best_count = (n, -float(n @ p[a])), count
    if best is None:
        return None
    n, d = best
    inliers = np.abs(p @ n + d) < threshold
    n, d = fit_plane(p[inliers])
    if allowed(n) or allowed(-n):
        inliers = np.abs(p @ n + d) < threshold
    else:  # the refit tilted out of the allowed cone: keep the hypothesis
        n, d = best
    return n, d, inliers
