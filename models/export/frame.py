"""The scan's up direction and the rotation that stands an export upright.

glTF defines +Y as up. Scanner and geodetic frames (E57, LAS, PTX, PTS, a levelled tripod) are
Z-up and a depth camera's optical frame (PCL's PCD convention) is Y-down, so a GLB that keeps the
scan's frame opens on its side or upside down. The writers keep every vertex in the scan's frame
and put one rotation on the root node (GLB) or the root Xform (USD) that maps the scan's up
direction onto +Y; ``UpFrame.to_scan_frame`` is its inverse, for platforms that want the raw
frame back.

``up`` is a unit 3-vector in the scan's frame; an axis name (``+z``, ``-y``, ...) is its
shorthand. The rotation is the smallest one that takes ``up`` to +Y (for +Z: x stays, z becomes
y, y becomes -z, as Blender's glTF exporter does); for ``up = -Y`` it is the half turn about X.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from models.errors import InvalidInput

#: axis name -> unit vector
AXES: dict[str, tuple[float, float, float]] = {
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}

#: where an up direction came from, in the order ``models.preprocess.up.infer_up`` tries them
UP_SOURCES = ("option", "floor", "format", "camera", "default")

#: the up direction assumed when nothing says otherwise (scanners and CAD are Z-up)
DEFAULT_UP: tuple[float, float, float] = AXES["+z"]


def parse_up(value: str | Sequence[float]) -> tuple[float, float, float]:
    """A unit up vector from an axis name (``+z``, ``z``, ``-Y``) or three numbers (``"0,0,1"``)."""
    if isinstance(value, str):
        text = value.strip().lower()
        if text in ("x", "y", "z"):
            text = "+" + text
        if text in AXES:
            return AXES[text]
        items: Sequence = [p for p in text.replace(";", ",").split(",") if p.strip()]
    else:
        items = value
    try:
        numbers = [float(v) for v in items]
    except (TypeError, ValueError):
        raise InvalidInput(
            f"up must be an axis ({', '.join(AXES)}) or three numbers x,y,z, got {value!r}",
            code="invalid_option",
            details={"field": "up"},
        ) from None
    vector = np.asarray(numbers, dtype=np.float64)
    if vector.shape != (3,) or not np.isfinite(vector).all() or not np.linalg.norm(vector) > 0:
        raise InvalidInput(
            f"up must be a non-zero, finite 3-vector, got {value!r}",
            code="invalid_option",
            details={"field": "up"},
        )
    unit = vector / np.linalg.norm(vector)
    return (float(unit[0]), float(unit[1]), float(unit[2]))


def axis_name(up: Sequence[float], tolerance: float = 1e-6) -> str | None:
    """``"+z"`` etc. when ``up`` is (within ``tolerance``) a signed coordinate axis, else None."""
    vector = np.asarray(up, dtype=np.float64)
    for name, axis in AXES.items():
        if np.abs(vector - np.asarray(axis)).max() <= tolerance:
            return name
    return None


def nearest_axis(direction: Sequence[float] | np.ndarray, max_angle_deg: float) -> str | None:
    """The signed axis within ``max_angle_deg`` of ``direction`` (any length), or None."""
    vector = np.asarray(direction, dtype=np.float64)
    norm = np.linalg.norm(vector)
    if not norm > 0:
        return None
    cosines = {name: float(np.dot(vector / norm, axis)) for name, axis in AXES.items()}
    best = max(cosines, key=cosines.__getitem__)
    return best if cosines[best] >= np.cos(np.radians(max_angle_deg)) else None


def rotation_to_y_up(up: Sequence[float]) -> np.ndarray:
    """(3, 3) float64 proper rotation R with ``R @ up = (0, 1, 0)``, the smallest such rotation."""
    u = np.asarray(up, dtype=np.float64)
    u = u / np.linalg.norm(u)
    y = np.array([0.0, 1.0, 0.0])
    c = float(u @ y)
    if c > 1.0 - 1e-12:
        return np.eye(3)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    axis = np.cross(u, y)
    s = float(np.linalg.norm(axis))
    k = axis / s
    skew = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    rotation = np.eye(3) + s * skew + (1.0 - c) * (skew @ skew)
    rotation[np.abs(rotation) < 1e-15] = 0.0
    return rotation


@dataclass(frozen=True)
class UpFrame:
    """The scan's up direction and where it came from (one of ``UP_SOURCES``)."""

    up: tuple[float, float, float] = DEFAULT_UP
    """(3,) unit vector in the scan's frame"""
    source: str = "default"
    """``option`` | ``floor`` | ``format`` | ``camera`` | ``default``"""

    def __post_init__(self) -> None:
        object.__setattr__(self, "up", parse_up(self.up))
        if self.source not in UP_SOURCES:
            raise InvalidInput(f"unknown up source {self.source!r}", code="invalid_option")

    @property
    def axis(self) -> str | None:
        """``"+z"`` etc., or None for a tilted up vector"""
        return axis_name(self.up)

    @property
    def to_y_up(self) -> np.ndarray:
        """(4, 4) float64: scan frame -> glTF's Y-up frame (a rotation)"""
        matrix = np.eye(4)
        matrix[:3, :3] = rotation_to_y_up(self.up)
        return matrix

    @property
    def to_scan_frame(self) -> np.ndarray:
        """(4, 4) float64: the inverse of ``to_y_up``"""
        return self.to_y_up.T

    def points_to_scan_frame(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) float64: points read from a GLB/USD (Y-up, root applied) back in the scan's frame."""
        return np.asarray(points, dtype=np.float64) @ rotation_to_y_up(self.up)

    def to_dict(self) -> dict:
        """What the files' metadata and the job report record (matrices row-major)."""
        return {
            "up": list(self.up),
            "up_axis": self.axis,
            "source": self.source,
            "to_y_up": self.to_y_up.tolist(),
            "to_scan_frame": self.to_scan_frame.tolist(),
        }

    @classmethod
    def from_dict(cls, value: dict) -> UpFrame:
        """The frame ``to_dict`` recorded (its ``up`` and ``source``; the matrices are derived again)."""
        return cls(tuple(value["up"]), value.get("source", "default"))


#: the frame of a scan about which nothing is known
DEFAULT_FRAME = UpFrame()
