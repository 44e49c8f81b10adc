"""Map a scan into the unit sphere the networks and the meshing grid work in, and back."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from models.errors import InvalidInput
from models.structures import PointCloud, Transform


def normalize_unit_sphere(cloud: PointCloud, margin: float = 0.0) -> tuple[PointCloud, Transform]:
    """Centre ``cloud`` on its bounding-box centre and scale it so the farthest point lies at
    radius ``1 - margin``.

    Returns the normalised cloud (points (N, 3) float32 in the unit sphere; ``scanner_positions``
    mapped with the same transform; normals unchanged because the scale is positive) and the
    ``Transform``, computed in float64, whose ``inverse_points``/``inverse_mesh`` restore the
    scan's frame and units. ``units`` and ``offset`` are carried unchanged so the caller can
    restore them; ``meta["normalisation"]`` records centre and scale.
    Raises ``InvalidInput`` (``no_points``, ``all_non_finite``, ``degenerate_points``,
    ``invalid_option`` for a margin outside [0, 1)).
    """
    if not 0.0 <= margin < 1.0:
        raise InvalidInput(f"margin must be in [0, 1), got {margin}", code="invalid_option")
    if len(cloud) == 0:
        raise InvalidInput("the input holds no points", code="no_points")
    p = cloud.points.astype(np.float64)
    finite = np.isfinite(p).all(axis=1)
    if not finite.any():
        raise InvalidInput("all points are non-finite", code="all_non_finite")
    pf = p[finite]
    center = 0.5 * (pf.min(axis=0) + pf.max(axis=0))
    radius = float(np.sqrt(((pf - center) ** 2).sum(axis=1).max()))
    if not radius > 0.0:
        raise InvalidInput("all points are identical", code="degenerate_points")
    transform = Transform(center=center, scale=(1.0 - margin) / radius)
    scanners = cloud.scanner_positions
    if scanners is not None:
        scanners = transform.apply_points(scanners)
    meta = {**cloud.meta, "normalisation": {"center": center.tolist(), "scale": transform.scale}}
    out = replace(cloud, points=transform.apply_points(p), scanner_positions=scanners, meta=meta)
    return out, transform
