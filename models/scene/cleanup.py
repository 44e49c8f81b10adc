"""Scene clean-up before object separation: floor and wall planes (RANSAC), statistical and
radius outliers, and returns too far from the scanner.

Decisions, written down once:

- RANSAC runs on a voxel-downsampled copy (at most ``ransac_points`` points) so its cost does not
  grow with the scan; the winning plane is refitted by least squares to its inliers and then
  applied to every point in one vectorised pass.
- The floor is the plane with the most inliers among those within ``max_tilt_deg`` of ``up``
  (when ``up`` is given), or the plane with the most inliers at all (``up=None``: camera-frame
  scans such as a Kinect's, whose table is not horizontal). Its up side is the scanner's side
  when the scan has scanner positions, otherwise the side holding more of the other points.
  Everything below the floor plus ``plane_threshold`` is removed (under-floor noise too).
- Walls are further planes perpendicular to the floor (within ``max_tilt_deg``) holding at least
  ``wall_min_share`` of the points; off by default, because the flat side of a large machine
  looks exactly like a wall.
- The threshold defaults to ``relative_threshold`` of the bounding-box diagonal, so the same
  config works for millimetre parts and georeferenced feet.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from jaxtyping import Float

from models.errors import InvalidInput
from models.ops.knn import knn
from models.preprocess import statistical_outliers, voxel_downsample
from models.preprocess.planes import ransac_plane
from models.structures import PointCloud


@dataclass(frozen=True)
class SceneCleanConfig:
    """What scene clean-up removes; steps run in field order."""

    max_range: float | None = None
    """drop points farther than this from the scanner that saw them (scan units); None keeps all"""
    remove_floor: bool = False
    """detect the floor (or table) plane by RANSAC and drop it and everything below it"""
    remove_walls: bool = False
    """also drop large planes perpendicular to the floor (needs remove_floor)"""
    up: tuple[float, float, float] | None = None
    """the scan's up direction, e.g. (0, 0, 1) for a levelled tripod or LAS; None: the dominant plane"""
    max_tilt_deg: float = 20.0
    """floor normals may deviate this much from ``up``; walls this much from perpendicular"""
    plane_threshold: float | None = None
    """RANSAC inlier distance in scan units; None: ``relative_threshold`` x bbox diagonal"""
    relative_threshold: float = 0.005
    """default inlier distance as a share of the bounding-box diagonal"""
    ransac_iterations: int = 300
    """plane hypotheses per detected plane"""
    ransac_points: int = 100_000
    """RANSAC sees at most this many points (voxel-downsampled, then seeded subsample)"""
    min_plane_share: float = 0.05
    """a floor must hold at least this share of the (downsampled) points"""
    wall_min_share: float = 0.1
    """a wall must hold at least this share of the (downsampled) points"""
    max_walls: int = 4
    """at most this many walls are removed"""
    statistical_std_ratio: float | None = None
    """statistical outliers (``models.preprocess.statistical_outliers``); None disables"""
    statistical_k: int = 16
    """neighbours of the statistical test"""
    radius: float | None = None
    """radius outliers: drop points with fewer than ``radius_min_neighbours`` others within this
    distance (scan units); None disables"""
    radius_min_neighbours: int = 4
    """neighbours required within ``radius``"""
    seed: int = 0
    """seed of RANSAC and subsampling"""

    def __post_init__(self) -> None:
        if self.remove_walls and not self.remove_floor:
            raise InvalidInput(
                "remove_walls needs remove_floor (walls are found relative to the floor)",
                code="invalid_option",
            )
        for name in ("max_range", "plane_threshold", "radius"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise InvalidInput(f"{name} must be > 0, got {value}", code="invalid_option")
        if self.up is not None and (len(self.up) != 3 or not np.linalg.norm(self.up) > 0):
            raise InvalidInput(f"up must be a non-zero 3-vector, got {self.up}", code="invalid_option")

    @property
    def enabled(self) -> bool:
        """Whether any clean-up step is switched on (range limit, floor removal, statistical or radius
        outliers; wall removal always comes with floor removal).
        """
        return any(
            (
                self.max_range is not None,
                self.remove_floor,
                self.statistical_std_ratio is not None,
                self.radius is not None,
            )
        )


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . x + d = 0`` in the cloud's local frame; normal points to the kept side."""

    normal: tuple[float, float, float]
    """(3,) unit normal"""
    d: float
    """offset"""
    kind: str
    """``floor`` or ``wall``"""
    removed: int
    """points removed with it"""

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) float64 signed distance, positive on the kept side."""
        return np.asarray(points, dtype=np.float64) @ np.asarray(self.normal) + self.d


@dataclass(frozen=True)
class SceneCleanReport:
    """What scene clean-up removed."""

    input_points: int
    far: int
    planes: tuple[Plane, ...]
    statistical: int
    radius: int
    output_points: int

    def to_dict(self) -> dict:
        """The report as a JSON-ready dict (each plane as a dict)."""
        out = asdict(self)
        out["planes"] = [asdict(p) for p in self.planes]
        return out


def _sample(points: np.ndarray, limit: int, threshold: float, seed: int) -> np.ndarray:
    """At most ``limit`` points, spread evenly: a seeded random pre-pick of 10 x ``limit`` (so the
    voxel pass never sorts a 50 M point scan: it cost 2 minutes at 10 M), then one point per
    ``threshold``-wide voxel (near-scanner floor is far denser than the rest), then a random cut.
    """
    rng = np.random.default_rng(seed)
    if len(points) > 10 * limit:
        points = points[np.sort(rng.choice(len(points), 10 * limit, replace=False))]
    idx = voxel_downsample(points, threshold)
    if len(idx) > limit:
        idx = np.sort(rng.choice(idx, limit, replace=False))
    return points[idx]


def radius_outliers(points: Float[np.ndarray, "N 3"], radius: float, min_neighbours: int) -> np.ndarray:
    """(N,) bool, True where fewer than ``min_neighbours`` other points lie within ``radius``."""
    n = len(points)
    k = min(min_neighbours + 1, n)
    if n <= 1:
        return np.ones(n, dtype=bool)
    dists = knn(points, points, k).dists
    return (dists[:, -1] > radius) | (k < min_neighbours + 1)


def far_from_scanner(cloud: PointCloud, max_range: float) -> np.ndarray:
    """(N,) bool, True where a point lies farther than ``max_range`` from its scanner (the one
    ``scan_index`` names, else the nearest scanner position); all False without poses.
    """
    poses = cloud.scanner_positions
    if poses is None or len(poses) == 0:
        return np.zeros(len(cloud), dtype=bool)
    poses = np.asarray(poses, dtype=np.float64)
    p = cloud.points.astype(np.float64)
    if cloud.scan_index is not None and int(cloud.scan_index.max(initial=0)) < len(poses):
        d = np.linalg.norm(p - poses[cloud.scan_index], axis=1)
    else:
        d = np.min(np.linalg.norm(p[:, None, :] - poses[None], axis=2), axis=1)
    return d > max_range


def _up_side(
    normal: np.ndarray, d: float, cloud: PointCloud, sample: np.ndarray, inliers: np.ndarray
) -> tuple[np.ndarray, float]:
    """The plane (normal, d) flipped, if needed, so that the normal points to the kept (up) side."""
    poses = cloud.scanner_positions
    if poses is not None and len(poses):
        side = np.asarray(poses, dtype=np.float64) @ normal + d
        if np.any(side != 0):
            return (normal, d) if np.sum(np.sign(side)) >= 0 else (-normal, -d)
    others = sample[~inliers] @ normal + d
    return (normal, d) if (others > 0).sum() >= (others < 0).sum() else (-normal, -d)


def clean_scene(
    cloud: PointCloud, config: SceneCleanConfig = SceneCleanConfig()
) -> tuple[PointCloud, SceneCleanReport]:
    """A copy of ``cloud`` without far returns, floor/walls and outliers, and what was removed."""
    n0 = len(cloud)
    keep = np.ones(n0, dtype=bool)
    far = 0
    if config.max_range is not None:
        bad = far_from_scanner(cloud, config.max_range)
        far = int(bad.sum())
        keep &= ~bad
    planes: list[Plane] = []
    pts = cloud.points
    if config.remove_floor and keep.sum() >= 3:
        kept_pts = pts[keep]
        diag = float(np.linalg.norm(kept_pts.max(axis=0) - kept_pts.min(axis=0)))
        thr = config.plane_threshold or config.relative_threshold * diag
        rng = np.random.default_rng(config.seed)
        sample = _sample(kept_pts, config.ransac_points, thr, config.seed)
        cos_tilt = np.cos(np.radians(config.max_tilt_deg))
        up = (
            None if config.up is None else np.asarray(config.up, dtype=np.float64) / np.linalg.norm(config.up)
        )
        floor_ok = (lambda n: True) if up is None else (lambda n: abs(n @ up) >= cos_tilt)
        found = ransac_plane(sample, thr, config.ransac_iterations, rng, floor_ok)
        if found is not None and found[2].mean() >= config.min_plane_share:
            n, d, inl = found
            n, d = _up_side(n, d, cloud, sample, inl)
            below = (pts.astype(np.float64) @ n + d < thr) & keep
            planes.append(Plane(tuple(n.tolist()), float(d), "floor", int(below.sum())))
            keep &= ~below
            if config.remove_walls:
                floor_n = n
                rest = sample[(sample @ n + d) >= thr]
                for _ in range(config.max_walls):
                    if len(rest) < 3:
                        break
                    wall_ok = lambda m: abs(m @ floor_n) <= np.sin(np.radians(config.max_tilt_deg))  # noqa: E731
                    got = ransac_plane(rest, thr, config.ransac_iterations, rng, wall_ok)
                    if got is None or got[2].sum() < config.wall_min_share * len(sample):
                        break
                    wn, wd, winl = got
                    wn, wd = (
                        (wn, wd)
                        if ((rest[~winl] @ wn + wd) > 0).sum() >= ((rest[~winl] @ wn + wd) < 0).sum()
                        else (-wn, -wd)
                    )
                    behind = (pts.astype(np.float64) @ wn + wd < thr) & keep
                    planes.append(Plane(tuple(wn.tolist()), float(wd), "wall", int(behind.sum())))
                    keep &= ~behind
                    rest = rest[(rest @ wn + wd) >= thr]
    statistical = 0
    if config.statistical_std_ratio is not None and keep.sum() > 2:
        idx = np.flatnonzero(keep)
        bad = statistical_outliers(pts[idx], config.statistical_k, config.statistical_std_ratio)
        statistical = int(bad.sum())
        keep[idx[bad]] = False
    radius = 0
    if config.radius is not None and keep.any():
        idx = np.flatnonzero(keep)
        bad = radius_outliers(pts[idx], config.radius, config.radius_min_neighbours)
        radius = int(bad.sum())
        keep[idx[bad]] = False
    report = SceneCleanReport(n0, far, tuple(planes), statistical, radius, int(keep.sum()))
    return (cloud if keep.all() else cloud.select(np.flatnonzero(keep))), report
