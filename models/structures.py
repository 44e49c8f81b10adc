"""Plain data structures shared by every stage of the pipeline.

Conventions: channels-last arrays, ``points: (N, 3) float32`` in the cloud's own frame and
units unless a docstring says otherwise. Structures are frozen; stages return new ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from models.errors import InvalidInput

#: metres per unit for every unit name the readers understand
METRES_PER_UNIT: dict[str, float] = {
    "m": 1.0,
    "mm": 1e-3,
    "cm": 1e-2,
    "um": 1e-6,
    "km": 1e3,
    "in": 0.0254,
    "ft": 0.3048,
    "us-ft": 1200.0 / 3937.0,
    "unknown": 1.0,
}


@dataclass(frozen=True)
class PointCloud:
    """A scan as the pipeline sees it.

    points: (N, 3) float32, in the file's frame and ``units`` (after ``offset`` is removed)
    normals: (N, 3) float32 unit vectors, or None
    colors: (N, 3) uint8 RGB, or None
    intensity: (N,) float32, or None
    units: unit name, a key of ``METRES_PER_UNIT``
    offset: (3,) float64 that was subtracted from georeferenced coordinates to keep float32
        precise; the true coordinate is ``points + offset``
    scanner_positions: (S, 3) float32 scanner origins in the same frame, when the file has poses
    scan_index: (N,) int32 which scanner position saw each point, or None
    source_format: the reader that produced it, e.g. ``"ply"``
    meta: free-form facts from the header (counts dropped, CRS text, ...)
    no_return_directions: (K, 3) float32 unit vectors: directions a gridded scan fired into and
        got no return from (PTX ``0 0 0``, an empty E57 cell, a PCD ``NaN``), or None
    no_return_scan_index: (K,) int32 the scanner position each of those was fired from
    """

    points: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    intensity: np.ndarray | None = None
    units: str = "m"
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=np.float64))
    scanner_positions: np.ndarray | None = None
    scan_index: np.ndarray | None = None
    source_format: str = "unknown"
    meta: dict = field(default_factory=dict)
    no_return_directions: np.ndarray | None = None
    no_return_scan_index: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {self.points.shape}")
        n = len(self.points)
        for name in ("normals", "colors"):
            value = getattr(self, name)
            if value is not None and value.shape != (n, 3):
                raise ValueError(f"{name} must be ({n}, 3), got {value.shape}")
        for name in ("intensity", "scan_index"):
            value = getattr(self, name)
            if value is not None and value.shape != (n,):
                raise ValueError(f"{name} must be ({n},), got {value.shape}")
        directions, index = self.no_return_directions, self.no_return_scan_index
        if (directions is None) != (index is None):
            raise ValueError("no_return_directions and no_return_scan_index come together")
        if directions is not None and index is not None and (directions.ndim != 2 or directions.shape[1] != 3
                                       or index.shape != (len(directions),)):  # fmt: skip
            raise ValueError(
                f"no-return directions (K, 3) and index (K,), got {directions.shape}, {index.shape}"
            )

    def __len__(self) -> int:
        return len(self.points)

    def select(self, index: np.ndarray) -> PointCloud:
        """A new cloud holding only ``index`` (boolean mask or integer indices) of every attribute."""

        def pick(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[index]

        return replace(
            self,
            points=self.points[index],
            normals=pick(self.normals),
            colors=pick(self.colors),
            intensity=pick(self.intensity),
            scan_index=pick(self.scan_index),
        )

    def require_normals(self) -> np.ndarray:
        """The normals (N, 3) of a cloud that must have them (the pipeline estimates them for
        every method that ``needs_normals``); ``InvalidInput(invalid_input)`` when there are none.
        """
        if self.normals is None:
            raise InvalidInput("this step needs a cloud with normals", code="invalid_input")
        return self.normals

    def with_points(self, points: np.ndarray, normals: np.ndarray | None = None) -> PointCloud:
        """A new cloud with new geometry; per-point attributes that no longer match are dropped."""
        same = len(points) == len(self.points)
        return replace(
            self,
            points=np.ascontiguousarray(points, dtype=np.float32),
            normals=normals,
            colors=self.colors if same else None,
            intensity=self.intensity if same else None,
            scan_index=self.scan_index if same else None,
        )

    @property
    def metres_per_unit(self) -> float:
        """Metres in one of the cloud's units (1.0 for a unit not in ``METRES_PER_UNIT``)."""
        return METRES_PER_UNIT.get(self.units, 1.0)


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh.

    vertices: (V, 3) float64 (float64 so that de-normalised georeferenced meshes keep precision)
    faces: (F, 3) int64, counter-clockwise seen from outside
    vertex_normals: (V, 3) float32 or None
    vertex_attributes: name -> (V,) array, e.g. ``{"distance_to_scan": ...}``
    units: unit name, as in ``PointCloud``
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_normals: np.ndarray | None = None
    vertex_attributes: dict = field(default_factory=dict)
    units: str = "m"

    def __post_init__(self) -> None:
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"vertices must be (V, 3), got {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise ValueError(f"faces must be (F, 3), got {self.faces.shape}")

    def to_trimesh(self):
        """The mesh as a ``trimesh.Trimesh`` with the same vertex order (no processing)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @classmethod
    def from_trimesh(cls, mesh, units: str = "m") -> Mesh:
        """A mesh with the vertices (float64) and faces (int64) of a trimesh, in ``units``."""
        return cls(
            vertices=np.asarray(mesh.vertices, dtype=np.float64),
            faces=np.asarray(mesh.faces, dtype=np.int64),
            units=units,
        )


@dataclass(frozen=True)
class Transform:
    """A similarity transform ``normalised = (x - center) * scale``.

    center: (3,) float64 in the source frame; scale: float, source units -> normalised units.
    ``inverse_points`` maps normalised coordinates back into the scan's frame and units.
    """

    center: np.ndarray
    scale: float

    @classmethod
    def identity(cls) -> Transform:
        """The transform that leaves coordinates unchanged (centre 0, scale 1)."""
        return cls(center=np.zeros(3), scale=1.0)

    def apply_points(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) source frame -> (N, 3) float32 normalised."""
        return ((np.asarray(points, dtype=np.float64) - self.center) * self.scale).astype(np.float32)

    def inverse_points(self, points: np.ndarray) -> np.ndarray:
        """points: (N, 3) normalised -> (N, 3) float64 source frame."""
        return np.asarray(points, dtype=np.float64) / self.scale + self.center

    def inverse_mesh(self, mesh: Mesh, units: str) -> Mesh:
        """``mesh`` with its vertices mapped back into the source frame and labelled ``units``."""
        return replace(mesh, vertices=self.inverse_points(mesh.vertices), units=units)
