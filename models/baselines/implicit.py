"""A classical occupancy field from oriented points (Hoppe et al. 1992, smoothed), the occupancy
provider that tiled reconstruction is tested with until the network's field plugs in.

For a query x with nearest points p_i (normals n_i, distances d_i), the signed distance is the
Gaussian-weighted mean of the plane distances ``n_i . (x - p_i)`` (weights
``exp(-(d_i^2 - d_0^2) / h^2)`` with ``h = bandwidth x spacing``; subtracting the nearest d_0
keeps far queries finite), negative inside because the normals point outward. The occupancy is
``sigmoid(-sdf / width)``: above 0.5 inside, a smooth function of x, so tiles blend and marching
cubes interpolates it well. ``spacing`` is the median nearest-neighbour distance of the points.

The field is intersected with the points' bounding box (grown by ``box_margin`` spacings):
where the scan has a large hole the plane distances extrapolate the nearest walls, and without
the box the underside of a part that stood on the floor would extrude to the edge of the grid;
with it the walls are capped flat at the lowest points. Known limits: a hole that is not at the
box boundary (a one-sided scan's back) is still bridged by extrapolated walls; sharp edges are
rounded at the scale of ``h``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Float

from models.errors import InvalidInput, ReconstructionFailed
from models.meshing import MeshingConfig, Occupancy, clean_mesh, extract_coarse_to_fine
from models.methods import GridOptions, MethodResult, ProgressFn, no_progress
from models.ops.hoppe import hoppe_distance
from models.ops.knn import KnnIndex
from models.structures import Mesh, PointCloud


@dataclass(frozen=True)
class HoppeConfig:
    """The smoothed Hoppe signed distance."""

    k: int = 12
    """nearest points averaged per query"""
    bandwidth: float = 2.0
    """Gaussian weight radius in point spacings"""
    width: float = 1.0
    """sigmoid width in point spacings (how soft the occupancy is across the surface)"""
    spacing_sample: int = 20_000
    """points used to measure the spacing"""
    box_margin: float | None = 1.0
    """intersect the field with the points' bounding box grown by this many spacings, so a scan
    open at the bottom (a part that stood on the floor) is capped at its lowest points instead of
    extruding its walls to the edge of the grid; None: no box"""


class HoppeOccupancy:
    """points (N, 3) with outward normals (N, 3) -> callable (M, 3) float32 -> (M,) float32 in [0, 1]."""

    def __init__(
        self,
        points: Float[np.ndarray, "N 3"],
        normals: Float[np.ndarray, "N 3"],
        config: HoppeConfig = HoppeConfig(),
    ):
        if normals is None or len(normals) != len(points):
            raise InvalidInput("the implicit field needs one normal per point", code="invalid_option")
        if len(points) < 4:
            raise InvalidInput(f"{len(points)} points, at least 4 are needed", code="too_few_points")
        self.points = np.ascontiguousarray(points, dtype=np.float32)
        self.normals = np.ascontiguousarray(normals, dtype=np.float32)
        self.index = KnnIndex(self.points)
        self.k = min(config.k, len(self.points))
        step = max(1, len(self.points) // config.spacing_sample)
        sample = self.points[::step]
        spacing = float(np.median(self.index.query(sample, 2).dists[:, 1]))
        diag = float(np.linalg.norm(self.points.max(axis=0) - self.points.min(axis=0)))
        self.spacing = max(spacing, 1e-6 * diag, 1e-12)
        self.h2 = (config.bandwidth * self.spacing) ** 2
        self.width = config.width * self.spacing
        if config.box_margin is None:
            self.box = None
        else:
            lo, hi = self.points.min(axis=0), self.points.max(axis=0)
            grow = config.box_margin * self.spacing
            self.box = ((lo + hi) / 2, (hi - lo) / 2 + grow)

    def signed_distance(self, query: Float[np.ndarray, "M 3"]) -> np.ndarray:
        """(M,) float32 smoothed signed distance, negative inside."""
        q = np.ascontiguousarray(query, dtype=np.float32)
        sdf, _ = hoppe_distance(self.index, self.normals, q, self.k, self.h2)
        if self.box is not None:
            centre, half = self.box
            # intersection with the box: the larger of the two signed distances
            sdf = np.maximum(sdf, (np.abs(q - centre) - half).max(axis=1))
        return sdf

    def __call__(self, query: Float[np.ndarray, "M 3"]) -> np.ndarray:
        """(M,) float32 occupancy in [0, 1]: a logistic of the smoothed signed distance, 1
        inside.
        """
        sdf = self.signed_distance(query)
        return (1.0 / (1.0 + np.exp(np.clip(sdf / self.width, -60, 60)))).astype(np.float32)


def hoppe_provider(cloud: PointCloud) -> HoppeOccupancy:
    """The occupancy provider: a tile's cloud (unit sphere, outward normals) -> its occupancy."""
    return HoppeOccupancy(cloud.points, cloud.require_normals())


def meshing_config(resolution: int) -> MeshingConfig:
    """Coarse-to-fine from the largest power-of-two divisor of ``resolution`` not below 32."""
    base = resolution
    while base % 2 == 0 and base // 2 >= 32:
        base //= 2
    return MeshingConfig(resolution=resolution, base_resolution=base)


def reconstruct_hoppe(cloud: PointCloud, params: GridOptions, progress: ProgressFn = no_progress) -> Mesh:
    """``implicit-hoppe``: cloud in the unit sphere with outward normals -> watertight mesh; with
    ``params.sight`` the scanners' free space is outside (``models.preprocess.sight``).
    """
    return run_hoppe(cloud, params, progress).mesh


def run_hoppe(cloud: PointCloud, params: GridOptions, progress: ProgressFn = no_progress) -> MethodResult:
    """``implicit-hoppe`` as a registered method: the mesh of ``reconstruct_hoppe`` and, with
    lines of sight, ``report["sight"]``: the volume they carved out of the field.
    """
    field: Occupancy = hoppe_provider(cloud)
    report: dict = {}
    if params.sight is not None:
        from models.preprocess.sight import CarvedOccupancy, removed_volume

        report["sight"] = removed_volume(field, params.sight)
        field = CarvedOccupancy(field, params.sight)
    result = extract_coarse_to_fine(
        field, meshing_config(params.resolution), lambda s, f: progress("implicit", f)
    )
    if len(result.mesh.faces) == 0:
        raise ReconstructionFailed("the implicit field has no surface")
    return MethodResult(mesh=clean_mesh(result.mesh), report=report)


#: classical occupancy methods, registered beside the baselines
