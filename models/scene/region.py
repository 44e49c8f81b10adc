"""Regions of interest: keep only the points inside a box (axis-aligned or oriented) or a ball.

Frame, decided once: a region is given in the scan's *true* frame and units, the coordinates
``c2r3d info`` prints (``points + offset`` for georeferenced LAS), so a surveyor can type the
numbers they see. Comparisons run in float64 after subtracting the offset from the region
instead of adding it to millions of points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from jaxtyping import Float

from models.errors import InvalidInput
from models.structures import PointCloud


def rotation_from_euler(yaw_deg: float = 0.0, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """(3, 3) float64 rotation R = Rz(yaw) @ Ry(pitch) @ Rx(roll); columns are the box axes."""
    y, p, r = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class Box:
    """A keep-box: centre, half extents along its own axes, and the rotation of those axes."""

    center: tuple[float, float, float]
    """(3,) centre in the scan's true frame and units"""
    half_size: tuple[float, float, float]
    """(3,) half extents along the box axes, > 0"""
    rotation: tuple[tuple[float, float, float], ...] = field(
        default=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    )
    """(3, 3) rotation whose columns are the box axes in the scan frame; identity = axis-aligned"""

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=np.float64)
        h = np.asarray(self.half_size, dtype=np.float64)
        r = np.asarray(self.rotation, dtype=np.float64)
        if c.shape != (3,) or h.shape != (3,) or r.shape != (3, 3):
            raise InvalidInput(
                "a crop box needs a 3-vector centre, 3 half sizes and a 3x3 rotation", code="invalid_option"
            )
        if not (np.isfinite(c).all() and np.isfinite(h).all() and (h > 0).all()):
            raise InvalidInput(
                f"bad crop box: centre {c.tolist()}, half sizes {h.tolist()}", code="invalid_option"
            )
        if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise InvalidInput("the crop box rotation is not a rotation matrix", code="invalid_option")
        object.__setattr__(self, "center", tuple(float(x) for x in c))
        object.__setattr__(self, "half_size", tuple(float(x) for x in h))
        object.__setattr__(self, "rotation", tuple(tuple(float(x) for x in row) for row in r))

    @classmethod
    def from_corners(cls, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> Box:
        """An axis-aligned box from its two corners (lo <= hi on every axis)."""
        lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        if lo_a.shape != (3,) or hi_a.shape != (3,) or not (lo_a < hi_a).all():
            raise InvalidInput(
                f"bad crop corners {list(lo)} .. {list(hi)}: need lo < hi", code="invalid_option"
            )
        return cls(center=tuple((lo_a + hi_a) / 2), half_size=tuple((hi_a - lo_a) / 2))

    @classmethod
    def oriented(
        cls,
        center: tuple[float, float, float],
        half_size: tuple[float, float, float],
        yaw_deg: float = 0.0,
        pitch_deg: float = 0.0,
        roll_deg: float = 0.0,
    ) -> Box:
        """An oriented box rotated by yaw (about z), pitch (y), roll (x), in degrees."""
        rot = rotation_from_euler(yaw_deg, pitch_deg, roll_deg)
        return cls(center=center, half_size=half_size, rotation=tuple(map(tuple, rot)))

    def contains(self, points: Float[np.ndarray, "N 3"], offset: np.ndarray | None = None) -> np.ndarray:
        """(N,) bool: points (in the cloud's local frame, true = points + offset) inside the box."""
        c = np.asarray(self.center) - (0.0 if offset is None else np.asarray(offset, dtype=np.float64))
        local = (np.asarray(points, dtype=np.float64) - c) @ np.asarray(self.rotation)
        return (np.abs(local) <= np.asarray(self.half_size)).all(axis=1)

    def to_dict(self) -> dict:
        """The box as a JSON-ready dict (rotation row by row)."""
        return {
            "center": list(self.center),
            "half_size": list(self.half_size),
            "rotation": [list(r) for r in self.rotation],
        }


@dataclass(frozen=True)
class Ball:
    """A region of interest from a point and a radius (``roi``)."""

    center: tuple[float, float, float]
    """(3,) in the scan's true frame and units"""
    radius: float
    """> 0, in the scan's units"""

    def __post_init__(self) -> None:
        c = np.asarray(self.center, dtype=np.float64)
        if c.shape != (3,) or not np.isfinite(c).all() or not (np.isfinite(self.radius) and self.radius > 0):
            raise InvalidInput(
                f"bad roi: centre {list(self.center)}, radius {self.radius}", code="invalid_option"
            )
        object.__setattr__(self, "center", tuple(float(x) for x in c))
        object.__setattr__(self, "radius", float(self.radius))

    def contains(self, points: Float[np.ndarray, "N 3"], offset: np.ndarray | None = None) -> np.ndarray:
        """(N,) bool: points (local frame) within ``radius`` of the centre."""
        c = np.asarray(self.center) - (0.0 if offset is None else np.asarray(offset, dtype=np.float64))
        d2 = ((np.asarray(points, dtype=np.float64) - c) ** 2).sum(axis=1)
        return d2 <= self.radius**2

    def to_dict(self) -> dict:
        """The sphere as a JSON-ready dict."""
        return {"center": list(self.center), "radius": self.radius}


def apply_region(
    cloud: PointCloud, crop: Box | None = None, roi: Ball | None = None
) -> tuple[PointCloud, dict]:
    """The points of ``cloud`` inside ``crop`` and ``roi`` (both when both are given), and a
    report {"input_points", "kept_points", "crop", "roi"}.

    Raises ``InvalidInput(code="empty_region")`` when nothing is left: a crop that misses the
    scan is a user error worth naming (its numbers are probably in the wrong frame or units).
    """
    keep = np.ones(len(cloud), dtype=bool)
    offset = np.asarray(cloud.offset, dtype=np.float64)
    # chunked so that a 50 M point scan never holds a (N, 3) float64 copy
    step = 4_000_000
    for region in (crop, roi):
        if region is None:
            continue
        for s in range(0, len(cloud), step):
            keep[s : s + step] &= region.contains(cloud.points[s : s + step], offset)
    report = {
        "input_points": len(cloud),
        "kept_points": int(keep.sum()),
        "crop": None if crop is None else crop.to_dict(),
        "roi": None if roi is None else roi.to_dict(),
    }
    if (crop is not None or roi is not None) and not keep.any():
        lo = (cloud.points.min(axis=0) + offset).tolist() if len(cloud) else None
        hi = (cloud.points.max(axis=0) + offset).tolist() if len(cloud) else None
        raise InvalidInput(
            "no point of the scan lies inside the crop/roi (regions are in the scan's true frame and units, "
            "as `c2r3d info` prints)",
            code="empty_region",
            details={"bbox_min": lo, "bbox_max": hi, **{k: report[k] for k in ("crop", "roi")}},
        )
    if keep.all():
        return cloud, report
    return cloud.select(np.flatnonzero(keep)), report
