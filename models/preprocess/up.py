"""Which way is up in a scan: the evidence, strongest first.

1. ``option``: the caller said so (CLI ``--up``, the service's ``up`` field).
2. ``floor``: the floor that scene clean-up removed: its normal, snapped to the nearest axis
   within ``max_tilt_deg``, else as it is.
3. ``format``: the file says (a GLB that c2r3d wrote records its scan's up) or the format
   defines a frame: LAS/LAZ (Z is elevation), E57, PTX and PTS (scanner frames, Z-up), glTF (Y-up).
4. ``camera``: a PCD from a depth camera: one viewpoint at the origin and every return in front
   of it along +Z is PCL's optical frame, whose up is -Y.
5. ``floor``: in a scan with genuine scanner poses (PLY, NPZ, ...), a large axis-aligned plane
   that every scanner stands above, seen at a slant, with the returns on the scanners' side.
6. ``default``: +Z (CAD and scanners).

A floor is looked for only under real scanner poses because, without them, the largest flat face
of a lone part (a plate's top) looks like a floor with the part beneath it; and it must be seen
at a slant, as a tripod sees the ground, because a face seen head-on (the front of a part in a
single view) has the scanner "above" it too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from models.export.frame import AXES, DEFAULT_UP, UpFrame, nearest_axis, parse_up
from models.preprocess.planes import ransac_plane
from models.preprocess.sight import usable_poses
from models.structures import PointCloud

#: source format -> the up axis its frame defines
FORMAT_UP: dict[str, str] = {
    "las": "+z",
    "laz": "+z",
    "e57": "+z",
    "ptx": "+z",
    "pts": "+z",
    "glb": "+y",
    "gltf": "+y",
}


@dataclass(frozen=True)
class UpConfig:
    """How strong the floor evidence must be."""

    max_tilt_deg: float = 10.0
    """a floor normal this close to an axis is snapped to it; farther, it is not used"""
    min_floor_share: float = 0.15
    """the floor holds at least this share of the sampled points"""
    sample_points: int = 20_000
    """the floor search sees at most this many points"""
    iterations: int = 200
    """RANSAC hypotheses per plane"""
    max_planes: int = 3
    """planes tried, largest first"""
    min_above_share: float = 0.97
    """share of the returns on or above the floor (the rest: outliers, a pit)"""
    min_incidence_deg: float = 35.0
    """median angle between the floor's normal and the rays that hit it (a tripod sees the
    ground at a slant; a face seen head-on is no floor)"""
    relative_threshold: float = 0.005
    """plane inlier distance as a share of the bounding-box diagonal"""
    seed: int = 0


def infer_up(
    cloud: PointCloud,
    override: str | Sequence[float] | None = None,
    floor_normal: Sequence[float] | None = None,
    config: UpConfig = UpConfig(),
) -> UpFrame:
    """The scan's up direction and its source (module docstring). ``floor_normal``: the up-side
    normal of a floor that scene clean-up already found.
    """
    if override is not None:
        return UpFrame(parse_up(override), "option")
    if floor_normal is not None:
        # a levelled scan's floor is snapped so that fitting noise does not tilt the export; a
        # tilted one (a depth camera looking down at a table) is the true up as it is
        axis = nearest_axis(floor_normal, config.max_tilt_deg)
        return UpFrame(AXES[axis] if axis else parse_up(floor_normal), "floor")
    if isinstance(declared := cloud.meta.get("up"), list | tuple):
        return UpFrame(tuple(declared), "format")
    if cloud.source_format in FORMAT_UP:
        return UpFrame(AXES[FORMAT_UP[cloud.source_format]], "format")
    if depth_camera_frame(cloud):
        return UpFrame(AXES["-y"], "camera")
    if (axis := floor_under_scanners(cloud, config)) is not None:
        return UpFrame(AXES[axis], "floor")
    return UpFrame(DEFAULT_UP, "default")


def depth_camera_frame(cloud: PointCloud) -> bool:
    """A PCD whose single viewpoint is the origin with every return in front of it (+Z)."""
    poses = cloud.scanner_positions
    if cloud.source_format != "pcd" or len(cloud) == 0:
        return False
    if poses is not None and (len(poses) != 1 or np.abs(np.asarray(poses, np.float64)).max() > 0):
        return False
    return bool(np.all(np.asarray(cloud.points)[:, 2] > 0))


def floor_under_scanners(cloud: PointCloud, config: UpConfig = UpConfig()) -> str | None:
    """The axis of a floor's up normal when the scan has genuine poses all above one large,
    axis-aligned plane on whose side the other returns lie; else None.
    """
    if cloud.scanner_positions is None or len(cloud) < 100 or not usable_poses(cloud)[0]:
        return None
    rng = np.random.default_rng(config.seed)
    points = np.asarray(cloud.points, dtype=np.float64)
    if len(points) > config.sample_points:
        points = points[rng.choice(len(points), config.sample_points, replace=False)]
    diagonal = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    threshold = config.relative_threshold * diagonal
    cos_tilt = np.cos(np.radians(config.max_tilt_deg))
    axes = np.asarray(list(AXES.values()))
    poses = np.asarray(cloud.scanner_positions, dtype=np.float64).reshape(-1, 3)
    candidates = points
    # the largest flat patch can be the part's own top face: try the next plane when the returns
    # are not all on the scanners' side of it
    for _ in range(config.max_planes):
        found = ransac_plane(
            candidates, threshold, config.iterations, rng, lambda n: bool(np.abs(axes @ n).max() >= cos_tilt)
        )
        if found is None or found[2].sum() < config.min_floor_share * len(points):
            return None
        normal, d, inliers = found
        side = poses @ normal + d
        if np.all(side > threshold) or np.all(side < -threshold):
            if side[0] < 0:
                normal, d = -normal, -d
            heights = points @ normal + d
            rays = candidates[inliers][:, None, :] - poses[None]
            slant = np.abs(rays @ normal) / np.maximum(np.linalg.norm(rays, axis=2), 1e-12)
            if (heights > -threshold).mean() >= config.min_above_share and np.median(
                slant.min(axis=1)
            ) <= np.cos(np.radians(config.min_incidence_deg)):
                return nearest_axis(normal, config.max_tilt_deg)
        candidates = candidates[~inliers]
    return None
