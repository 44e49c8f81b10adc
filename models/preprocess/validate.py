"""Reject point sets that no surface method can use, with a stable ``InvalidInput`` code each."""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from models.errors import InvalidInput

#: default relative tolerance for the PCA flatness tests (see ``validate_geometry``)
FLATNESS_TOLERANCE = 1e-5


def validate_geometry(
    points: Float[np.ndarray, "N 3"],
    min_points: int = 16,
    flatness_tolerance: float = FLATNESS_TOLERANCE,
) -> None:
    """Raise ``InvalidInput`` unless ``points`` span a volume.

    points: (N, 3) any float dtype; non-finite rows are ignored here (``clean`` drops them).
    Codes, checked in this order:

    - ``no_points``: N == 0
    - ``all_non_finite``: no row is finite
    - ``too_few_points``: fewer than ``min_points`` finite rows
    - ``degenerate_points``: every finite point is the same (extent 0 up to float32 precision)
    - ``collinear_points``: the second PCA standard deviation is below
      ``flatness_tolerance * extent`` (extent = bounding-box diagonal)
    - ``coplanar_points``: the third PCA standard deviation is below ``flatness_tolerance * extent``

    The flatness tests use standard deviations (square roots of the covariance eigenvalues)
    relative to the extent, so they are independent of the units. 1e-5 is far below any real
    scan noise (a 1 m wall scanned with 0.1 mm noise scores 1e-4) and far above float32
    round-off of coordinates near the origin (~1e-7), so only genuinely flat inputs fail.
    """
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InvalidInput(f"points must be (N, 3), got {pts.shape}", code="invalid_option")
    if len(pts) == 0:
        raise InvalidInput("the input holds no points", code="no_points")
    finite = np.isfinite(pts).all(axis=1)
    n_finite = int(finite.sum())
    if n_finite == 0:
        raise InvalidInput(
            f"all {len(pts)} points are non-finite (NaN or inf)",
            code="all_non_finite",
            details={"points": len(pts)},
        )
    if n_finite < min_points:
        raise InvalidInput(
            f"{n_finite} usable points, at least {min_points} are needed",
            code="too_few_points",
            details={"points": n_finite, "min_points": min_points},
        )
    lo, hi, magnitude, cov = _moments(pts, finite)
    extent = float(np.linalg.norm(hi - lo))
    # float32 resolution at the coordinates' magnitude: anything below it is one point
    resolution = float(np.finfo(np.float32).eps) * max(magnitude, 1e-30)
    if extent <= resolution:
        raise InvalidInput(
            f"all {n_finite} points are identical", code="degenerate_points", details={"points": n_finite}
        )
    sigma = np.sqrt(np.clip(np.linalg.eigvalsh(cov)[::-1], 0.0, None))  # descending
    ratios = sigma / extent
    details = {"points": n_finite, "extent": extent, "pca_std_over_extent": ratios.tolist()}
    if ratios[1] < flatness_tolerance:
        raise InvalidInput("all points lie on one line", code="collinear_points", details=details)
    if ratios[2] < flatness_tolerance:
        raise InvalidInput("all points lie in one plane", code="coplanar_points", details=details)


#: rows per pass of ``_moments``: float64 copies of this many rows at a time, not of the whole scan
MOMENT_CHUNK = 1 << 20


def _moments(points: np.ndarray, finite: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Bounding box, largest absolute coordinate and covariance (3, 3) of the finite
    rows of ``points`` (N, 3), in float64, a chunk at a time (a scan of millions of points is
    checked without a float64 copy of it). The sums are taken about the first finite point, so
    they do not cancel for a scan far from the origin.
    """
    origin = points[int(np.argmax(finite))].astype(np.float64)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    magnitude, count = 0.0, 0
    total = np.zeros(3)
    outer = np.zeros((3, 3))
    for start in range(0, len(points), MOMENT_CHUNK):
        chunk = points[start : start + MOMENT_CHUNK][finite[start : start + MOMENT_CHUNK]].astype(np.float64)
        if not len(chunk):
            continue
        lo, hi = np.minimum(lo, chunk.min(axis=0)), np.maximum(hi, chunk.max(axis=0))
        magnitude = max(magnitude, float(np.abs(chunk).max()))
        chunk -= origin
        total += chunk.sum(axis=0)
        outer += chunk.T @ chunk
        count += len(chunk)
    shifted_mean = total / count
    cov = outer / count - np.outer(shifted_mean, shifted_mean)
    return lo, hi, magnitude, cov
