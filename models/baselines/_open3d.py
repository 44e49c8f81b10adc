"""Conversions between the project's structures and open3d, and the one check that turns open3d's
silent failures into typed errors.

open3d's surface reconstructors return an empty mesh and print a warning instead of raising
(isl-org/Open3D#6548), so every baseline passes its raw output through ``checked_mesh``.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from jaxtyping import Float

from models import preprocess
from models.errors import ReconstructionFailed
from models.ops.knn import knn
from models.structures import Mesh, PointCloud

#: open3d prints its warnings to stdout, which would corrupt a CLI's output; errors still show
QUIET = o3d.utility.VerbosityLevel.Error


def with_normals(cloud: PointCloud, k: int = 16) -> PointCloud:
    """The cloud itself when it has normals, else a copy with PCA normals from ``models.preprocess``."""
    if cloud.normals is not None:
        return cloud
    return preprocess.estimate_normals(cloud, k=k)


def to_o3d_cloud(cloud: PointCloud) -> o3d.geometry.PointCloud:
    """PointCloud (points (N, 3), optional normals (N, 3)) -> open3d cloud in float64."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(cloud.points, dtype=np.float64)))
    if cloud.normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.asarray(cloud.normals, dtype=np.float64))
    return pcd


def mean_spacing(points: Float[np.ndarray, "N 3"]) -> float:
    """Mean distance from each point to its nearest other point (the scan's sampling step)."""
    if len(points) < 2:
        raise ReconstructionFailed("need at least two points to measure the point spacing")
    d = knn(points, points, k=2).dists[:, 1]
    d = d[d > 0]
    if len(d) == 0:
        raise ReconstructionFailed("all points coincide; no point spacing to build a surface from")
    return float(np.mean(d))


#: a mesh whose bounding box is smaller than this share of the input's is a degenerate result
MIN_EXTENT_SHARE = 0.25


def checked_mesh(
    mesh: o3d.geometry.TriangleMesh, method: str, units: str, points: Float[np.ndarray, "N 3"]
) -> Mesh:
    """open3d mesh -> Mesh (vertices (V, 3) float64, faces (F, 3) int64) after removing what open3d
    leaves behind (unreferenced and duplicated vertices, degenerate triangles).

    Raises ReconstructionFailed when nothing usable is left: no faces, non-finite vertices, a
    surface of zero area, or a mesh covering only a sliver of the input ``points`` (its
    bounding-box diagonal under ``MIN_EXTENT_SHARE`` of theirs).
    """
    mesh.remove_duplicated_vertices()
    mesh.remove_degenerate_triangles()
    cancel_back_to_back_faces(mesh)
    mesh.remove_duplicated_triangles()
    mesh.remove_unreferenced_vertices()
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.triangles, dtype=np.int64)
    if len(faces) == 0 or len(vertices) < 3:
        raise ReconstructionFailed(
            f"{method} produced an empty mesh", details={"method": method, "faces": int(len(faces))}
        )
    if not np.isfinite(vertices).all():
        raise ReconstructionFailed(f"{method} produced non-finite vertices", details={"method": method})
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    if not area > 0:
        raise ReconstructionFailed(f"{method} produced a mesh of zero area", details={"method": method})
    used = vertices[np.unique(faces)]
    mesh_extent = float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
    input_extent = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    if mesh_extent < MIN_EXTENT_SHARE * input_extent:
        raise ReconstructionFailed(
            f"{method} produced a degenerate mesh covering {mesh_extent / input_extent:.1%} of the scan's extent",
            details={"method": method, "faces": int(len(faces)), "extent_share": mesh_extent / input_extent},
        )
    return Mesh(vertices=vertices, faces=faces, units=units)


def cancel_back_to_back_faces(mesh: o3d.geometry.TriangleMesh) -> o3d.geometry.TriangleMesh:
    """Remove both triangles of every pair that share their three vertices with opposite winding
    (in place; returns the mesh).

    open3d's Poisson extraction occasionally emits such pairs: a zero-volume fin whose two faces
    make their edges non-manifold (three or four faces on one edge). The pair bounds nothing, so
    removing both changes no surface point that anything else covers; open3d's own
    ``remove_duplicated_triangles`` would keep one of the two and leave the edges non-manifold.
    """
    faces = np.asarray(mesh.triangles, dtype=np.int64)
    if len(faces) < 2:
        return mesh
    key = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    shared = counts[inverse] == 2
    if not shared.any():
        return mesh
    # the parity of the permutation that sorts a face tells its winding relative to the sorted key
    order = np.argsort(faces, axis=1)
    parity = (
        (order[:, 0] > order[:, 1]).astype(int) + (order[:, 0] > order[:, 2]) + (order[:, 1] > order[:, 2])
    ) % 2
    winding_sum = np.bincount(inverse, weights=np.where(parity == 0, 1, -1), minlength=len(counts))
    opposite = shared & (winding_sum[inverse] == 0)
    if opposite.any():
        mesh.remove_triangles_by_mask(opposite)
    return mesh


def keep_largest_component(mesh: o3d.geometry.TriangleMesh) -> o3d.geometry.TriangleMesh:
    """Drop every triangle outside the largest edge-connected cluster (in place; returns the mesh)."""
    if len(mesh.triangles) == 0:
        return mesh
    with o3d.utility.VerbosityContextManager(QUIET):
        labels, counts, _ = mesh.cluster_connected_triangles()
    cluster_of = np.asarray(labels)
    sizes = np.asarray(counts)
    if len(sizes) > 1:
        mesh.remove_triangles_by_mask((cluster_of != int(np.argmax(sizes))).tolist())
        mesh.remove_unreferenced_vertices()
    return mesh
