"""Remove what a scanner gets wrong: non-finite rows, duplicates, isolated outliers, clutter."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from models.errors import InvalidInput
from models.ops.knn import knn
from models.structures import PointCloud


@dataclass(frozen=True)
class CleanConfig:
    """What ``clean`` removes. Steps run in field order; a disabled step removes nothing."""

    drop_non_finite: bool = True
    """drop rows with a NaN or inf coordinate (always needed before any other step)"""
    duplicate_tolerance: float | None = 1e-6
    """merge points closer than this fraction of the bounding-box diagonal (quantised to a grid of
    that cell size, first point kept); 0 removes exact duplicates only; None keeps duplicates"""
    outlier_k: int = 16
    """neighbours whose mean distance scores each point for the statistical outlier test"""
    outlier_std_ratio: float | None = 3.0
    """drop points whose mean kNN distance exceeds mean + ratio * std over the cloud; None disables"""
    crop_min: tuple[float, float, float] | None = None
    """lower corner of an axis-aligned keep-box in the cloud's ``points`` frame and units"""
    crop_max: tuple[float, float, float] | None = None
    """upper corner of the keep-box; both corners or neither"""


@dataclass(frozen=True)
class CleanReport:
    """How many points each step of ``clean`` removed."""

    input_points: int
    """points before cleaning"""
    non_finite: int
    """rows with a NaN/inf coordinate"""
    cropped: int
    """points outside the crop box"""
    duplicates: int
    """exact or near duplicates merged away"""
    outliers: int
    """statistical outliers"""
    output_points: int
    """points left"""

    def to_dict(self) -> dict[str, int]:
        """The counts as a JSON-ready dict."""
        return asdict(self)


def _duplicate_keep(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices of the first point in each cell of a grid ``tolerance * diagonal`` wide (sorted)."""
    p = points.astype(np.float64)
    lo = p.min(axis=0)
    diag = float(np.linalg.norm(p.max(axis=0) - lo))
    if tolerance > 0 and diag > 0:
        keys = np.floor((p - lo) / (tolerance * diag)).astype(np.int64)
    else:
        keys = np.ascontiguousarray(points)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


def statistical_outliers(points: np.ndarray, k: int, std_ratio: float) -> np.ndarray:
    """(N,) bool, True where the mean distance to the ``k`` nearest other points exceeds
    ``mean + std_ratio * std`` of that score over the cloud (open3d's rule).
    """
    n = len(points)
    if n <= 2:
        return np.zeros(n, dtype=bool)
    k_eff = min(k + 1, n)
    # the first neighbour is the point itself
    score = knn(points, points, k_eff).dists[:, 1:].astype(np.float64).mean(axis=1)
    return score > score.mean() + std_ratio * score.std()


def clean(cloud: PointCloud, config: CleanConfig = CleanConfig()) -> tuple[PointCloud, CleanReport]:
    """A cleaned copy of ``cloud`` and the counts removed by each step.

    The result may be empty or degenerate: run ``validate_geometry`` on it before reconstruction.
    Raises ``InvalidInput(code="invalid_option")`` for a malformed crop box.
    """
    n0 = len(cloud)
    keep = np.arange(n0)
    pts = cloud.points

    non_finite = 0
    if config.drop_non_finite:
        ok = np.isfinite(pts).all(axis=1)
        non_finite = int((~ok).sum())
        keep = keep[ok]

    cropped = 0
    if (config.crop_min is None) != (config.crop_max is None):
        raise InvalidInput("crop_min and crop_max must be given together", code="invalid_option")
    if config.crop_min is not None:
        lo = np.asarray(config.crop_min, dtype=np.float64)
        hi = np.asarray(config.crop_max, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo <= hi):
            raise InvalidInput(f"bad crop box {lo} .. {hi}", code="invalid_option")
        p = pts[keep]
        inside = np.all((p >= lo) & (p <= hi), axis=1)
        cropped = int((~inside).sum())
        keep = keep[inside]

    duplicates = 0
    if config.duplicate_tolerance is not None and len(keep) > 1:
        first = _duplicate_keep(pts[keep], config.duplicate_tolerance)
        duplicates = len(keep) - len(first)
        keep = keep[first]

    outliers = 0
    if config.outlier_std_ratio is not None and len(keep) > 2:
        bad = statistical_outliers(pts[keep], config.outlier_k, config.outlier_std_ratio)
        outliers = int(bad.sum())
        keep = keep[~bad]

    report = CleanReport(
        input_points=n0,
        non_finite=non_finite,
        cropped=cropped,
        duplicates=duplicates,
        outliers=outliers,
        output_points=len(keep),
    )
    return cloud.select(keep), report
