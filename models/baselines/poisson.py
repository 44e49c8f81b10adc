"""Screened Poisson surface reconstruction (Kazhdan & Hoppe 2013, open3d 0.20) with density trimming.

Poisson always closes the surface it fits, including across the parts of an object the scanner
never saw; open3d reports for each output vertex the density of the samples that support it, and
vertices far below the typical density are those invented surfaces. We trim them, keep the
largest connected component, and leave it to the pipeline's ``mesh_quality`` to say whether the
result is still watertight: on a complete scan trimming removes nothing and the surface stays
closed; on a partial scan the unsupported side is removed and the mesh honestly comes out open.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from models.baselines._open3d import (
    QUIET,
    cancel_back_to_back_faces,
    checked_mesh,
    keep_largest_component,
    to_o3d_cloud,
    with_normals,
)
from models.errors import ReconstructionFailed
from models.methods import GridOptions, MethodResult, ProgressFn
from models.structures import Mesh, PointCloud

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PoissonConfig:
    """Settings of the Poisson baseline that callers do not choose per request."""

    scale: float = 1.1
    """edge of the reconstruction cube over the edge of the samples' bounding cube (open3d's ``scale``)"""
    min_depth: int = 5
    """smallest octree depth a resolution maps to"""
    max_depth: int = 11
    """largest octree depth a resolution maps to (depth 11 is already ~2k cells per axis)"""
    trim_below_median: float = 1.5
    """drop vertices whose density is more than this below the median density; open3d's density is
    on a log2 scale (octree levels), so 1.5 means roughly 3x less support than a typical vertex"""
    keep_largest_component: bool = True
    """after trimming, keep only the largest connected piece (drops floating blobs)"""
    normal_k: int = 16
    """neighbours for PCA normals when the cloud has none"""


def depth_for_resolution(resolution: int, config: PoissonConfig = PoissonConfig()) -> int:
    """The octree depth whose finest cells match ``resolution`` cells per axis (128 -> 7, 256 -> 8)."""
    if resolution < 2:
        raise ValueError(f"resolution must be >= 2, got {resolution}")
    return int(min(max(round(math.log2(resolution)), config.min_depth), config.max_depth))


def reconstruct_poisson(
    cloud: PointCloud, params: GridOptions, progress: ProgressFn, config: PoissonConfig = PoissonConfig()
) -> Mesh:
    """cloud: points (N, 3) in the unit sphere (normals estimated when absent) -> trimmed Poisson
    mesh in the same frame; per-vertex ``density`` kept in ``vertex_attributes``.

    Raises ReconstructionFailed when open3d returns nothing or trimming leaves nothing.
    """
    cloud = with_normals(cloud, k=config.normal_k)
    progress("poisson", 0.1)
    depth = depth_for_resolution(params.resolution, config)
    with o3d.utility.VerbosityContextManager(QUIET):
        mesh, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
            to_o3d_cloud(cloud), depth=depth, scale=config.scale, linear_fit=False
        )
    density = np.asarray(densities, dtype=np.float64)
    progress("poisson", 0.8)
    if len(mesh.triangles) == 0 or len(density) != len(mesh.vertices):
        raise ReconstructionFailed(
            "poisson produced an empty mesh", details={"method": "poisson", "depth": depth}
        )
    threshold = float(np.median(density)) - config.trim_below_median
    trimmed = density < threshold
    log.debug(
        "poisson depth %d: trimming %d of %d vertices below density %.2f",
        depth,
        trimmed.sum(),
        len(density),
        threshold,
    )
    if trimmed.any():
        mesh.remove_vertices_by_mask(trimmed.tolist())
        density = density[~trimmed]
    # carry the density through the clean-up below by storing it as a colour channel, which
    # open3d filters together with the vertices
    mesh.vertex_colors = o3d.utility.Vector3dVector(np.repeat(density[:, None], 3, axis=1))
    cancel_back_to_back_faces(mesh)
    if config.keep_largest_component:
        keep_largest_component(mesh)
    result = checked_mesh(mesh, "poisson", cloud.units, cloud.points)
    kept_density = np.asarray(mesh.vertex_colors)[:, 0].astype(np.float32)
    progress("poisson", 1.0)
    return Mesh(
        vertices=result.vertices,
        faces=result.faces,
        vertex_attributes={"density": kept_density} if len(kept_density) == len(result.vertices) else {},
        units=cloud.units,
    )


def reconstruct_poisson_hull(
    cloud: PointCloud, params: GridOptions, progress: ProgressFn, config: PoissonConfig = PoissonConfig()
) -> MethodResult:
    """``poisson-hull``: the trimmed screened Poisson mesh clipped by the scanners' depth hull:
    faces whose centroid a scanner looked through (``params.sight``, ``models.preprocess.sight``)
    are removed, so Poisson's bubbles into observed empty space go; ``report["sight"]`` says
    which share. Without lines of sight it is ``poisson``.
    """
    mesh = reconstruct_poisson(cloud, params, progress, config)
    if params.sight is None:
        return MethodResult(mesh=mesh)
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    keep = ~params.sight.free(centroids)
    if not keep.any():
        raise ReconstructionFailed(
            "every face of the Poisson mesh lies in space the scanners saw empty",
            details={"method": "poisson-hull"},
        )
    faces = mesh.faces[keep]
    used = np.unique(faces)
    remap = np.full(len(mesh.vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    attributes = {k: v[used] for k, v in mesh.vertex_attributes.items() if len(v) == len(mesh.vertices)}
    clipped = Mesh(
        vertices=mesh.vertices[used], faces=remap[faces], vertex_attributes=attributes, units=mesh.units
    )
    return MethodResult(mesh=clipped, report={"sight": {"removed_face_share": float(1.0 - keep.mean())}})
