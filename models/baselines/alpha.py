"""Alpha shapes (Edelsbrunner & Mücke 1994, open3d 0.20).

The alpha complex keeps the Delaunay tetrahedra whose circumscribed sphere is smaller than
``alpha`` and returns their boundary. Surface samples of a closed object only form solid
tetrahedra once ``alpha`` approaches the object's thickness, so a single fixed alpha is either
full of holes (small) or fills every concavity (large). We build the Delaunay tetrahedralisation
once and walk a ladder of alphas from small to large, stopping at the first whose largest
component is watertight; if none is, the largest alpha's result is returned as it is (the
pipeline reports it as not watertight). Normals are not needed. ``GridOptions.resolution`` does
not apply.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from models.baselines._open3d import QUIET, checked_mesh, keep_largest_component
from models.errors import ReconstructionFailed
from models.methods import MethodOptions, ProgressFn
from models.structures import Mesh, PointCloud

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AlphaConfig:
    """Settings of the alpha-shape baseline."""

    alphas: tuple[float, ...] = (0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.5, 3.0)
    """alpha radii in unit-sphere units, tried in ascending order; the last ones approach the convex
    hull, which near-coplanar surface samples (tetrahedra with huge circumspheres) need to close"""
    jitter: float = 1e-6
    """standard deviation (unit-sphere units) of the seeded noise added before the Delaunay step:
    exactly coplanar samples (flat faces of machined parts) make qhull 60x slower (20k box samples:
    22 s instead of 0.35 s); 1e-6 is four orders of magnitude below any scan's point spacing"""
    keep_largest_component: bool = True
    """keep only the largest connected piece of the result"""


def _alpha_mesh(pcd, alpha: float, tetra, pt_map, keep_largest: bool) -> o3d.geometry.TriangleMesh:
    with o3d.utility.VerbosityContextManager(QUIET):
        mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_alpha_shape(pcd, alpha, tetra, pt_map)
    mesh.remove_duplicated_vertices()
    mesh.remove_degenerate_triangles()
    mesh.remove_unreferenced_vertices()
    if keep_largest:
        keep_largest_component(mesh)
    return mesh


def _is_closed(mesh: o3d.geometry.TriangleMesh) -> bool:
    """Every edge shared by exactly two triangles. (open3d's ``is_watertight`` also runs a
    self-intersection test that is far too slow to call once per alpha.)
    """
    faces = np.asarray(mesh.triangles, dtype=np.int64)
    if len(faces) == 0:
        return False
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool((counts == 2).all())


def reconstruct_alpha(
    cloud: PointCloud, params: MethodOptions, progress: ProgressFn, config: AlphaConfig = AlphaConfig()
) -> Mesh:
    """cloud: points (N, 3) in the unit sphere -> boundary of the alpha complex for the smallest
    alpha of the ladder that closes the surface. Raises ReconstructionFailed when the points admit
    no tetrahedralisation (e.g. coplanar) or every alpha gives an empty mesh.
    """
    if len(cloud) < 4:
        raise ReconstructionFailed("alpha shapes need at least four points", details={"method": "alpha"})
    rng = np.random.default_rng(params.seed)
    points = np.asarray(cloud.points, dtype=np.float64) + rng.normal(
        scale=config.jitter, size=cloud.points.shape
    )
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    try:
        with o3d.utility.VerbosityContextManager(QUIET):
            tetra, pt_map = o3d.geometry.TetraMesh.create_from_point_cloud(pcd)
    except RuntimeError as exc:  # qhull failures (flat or degenerate input) surface as RuntimeError
        raise ReconstructionFailed(
            f"alpha: Delaunay tetrahedralisation failed: {exc}", details={"method": "alpha"}
        ) from exc
    if len(tetra.tetras) == 0:
        raise ReconstructionFailed("alpha: Delaunay tetrahedralisation is empty", details={"method": "alpha"})
    alphas = sorted(config.alphas)
    mesh = None
    for i, alpha in enumerate(alphas):
        mesh = _alpha_mesh(pcd, alpha, tetra, pt_map, config.keep_largest_component)
        progress("alpha", (i + 1) / len(alphas))
        if _is_closed(mesh):
            log.debug("alpha: closed at alpha=%.3g", alpha)
            break
    if mesh is None:
        raise ReconstructionFailed("alpha shapes need at least one alpha to try", details={"method": "alpha"})
    result = checked_mesh(mesh, "alpha", cloud.units, cloud.points)
    return Mesh(
        vertices=result.vertices,
        faces=result.faces,
        vertex_attributes={"alpha": np.full(len(result.vertices), alpha, dtype=np.float32)},
        units=cloud.units,
    )
