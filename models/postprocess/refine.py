"""Refine a closed mesh towards the observed surface: each vertex near the scan moves onto the
scan's local tangent plane, vertices far from it stay where the method put them.

A learned occupancy field is smooth at the grid's scale and, after a short training, often a
voxel or two off the surface the scanner saw; the scan itself is exact there (up to its noise).
For every mesh vertex v with unit normal n_v:

- take its ``neighbours`` nearest scan points p_j with oriented normals n_j, and keep those with
  ``|p_j - v| < radius`` whose normal agrees with the vertex's (``n_j . n_v > normal_agreement``):
  the two faces of a thin plate have opposite normals, so a vertex of one face never snaps to the
  other face's points;
- with at least ``min_agreeing`` of them, fit the plane through their mean c with their mean
  normal n, and move v along n by its signed distance to that plane, scaled by
  ``1 - d_min / radius`` (d_min: the nearest agreeing point), so the move fades out at the edge of
  the observed region instead of leaving a step.

The passes change only vertex positions, never the faces, so a watertight mesh stays watertight
(a vertex moves at most ``radius`` per pass; the fade and the normal test keep neighbouring
vertices' moves alike). Before them, ``RefineConfig.drop_unseen_enclosed`` may remove whole
closed shells enclosed in the part that no scan point touches, and ``smooth_iterations`` Taubin
passes may smooth the mesh (``bench.refine_variants`` measures both).
``iterations`` repeats the pass with the updated vertex normals. Radius in the units of the
points (the pipeline passes ``RefineConfig.radius`` x the cloud's bounding-box diagonal).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from jaxtyping import Float

from models.ops.knn import KnnIndex
from models.structures import Mesh


@dataclass(frozen=True)
class RefineConfig:
    """How far and how eagerly vertices move towards the scan."""

    radius: float = 0.03
    """the largest move, and the reach of the scan points a vertex uses: a share of the cloud's
    bounding-box diagonal (bench: 0.02-0.05 all gain; 0.03 x 2 passes is the default)"""
    neighbours: int = 16
    """scan points considered per vertex"""
    min_agreeing: int = 6
    """agreeing scan points needed to fit a plane (fewer: the vertex stays)"""
    normal_agreement: float = 0.5
    """cosine between a scan normal and the vertex normal for the point to count"""
    iterations: int = 2
    """passes (vertex normals recomputed between them)"""
    smooth_iterations: int = 5
    """Taubin passes (``models.postprocess.smooth``, volume kept) before the first pass: they
    remove the marching-cubes staircase where the scan saw nothing, the passes then put the seen
    part back onto the scan; 0: none (the default is chosen on the validation split by
    ``bench.refine_variants``)"""
    drop_unseen_enclosed: bool = True
    """first remove closed components enclosed by another one that the scan does not touch
    (``drop_unseen_enclosed``): a scanner outside a part cannot see an enclosed void"""

    def __post_init__(self) -> None:
        if not 0 < self.radius <= 0.2:
            raise ValueError(f"radius must be in (0, 0.2] of the diagonal, got {self.radius}")
        if not 1 <= self.min_agreeing <= self.neighbours:
            raise ValueError("min_agreeing must be between 1 and neighbours")
        if self.iterations < 1:
            raise ValueError("iterations must be >= 1")
        if self.smooth_iterations < 0:
            raise ValueError("smooth_iterations must be >= 0")


def vertex_normals(vertices: Float[np.ndarray, "V 3"], faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit area-weighted vertex normals (zero for isolated vertices)."""
    tri = vertices[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 x area
    out = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(out, faces[:, corner], face_n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0)


def drop_unseen_enclosed(
    mesh: Mesh, points: Float[np.ndarray, "N 3"], radius: float, min_seen_share: float = 0.05
) -> tuple[Mesh, int]:
    """mesh, scan points (same frame), radius in its units -> (the mesh without every component
    that lies inside another component and has fewer than ``min_seen_share`` of its vertices
    within ``radius`` of a scan point; how many were removed).

    Such a shell is the method's guess (a learned field leaves small voids deep inside thick
    solids), not the scan's: from outside a part an enclosed void cannot be seen. A void whose wall
    was sampled (a cloud taken from CAD with its inner surfaces) is kept. The outer surface is
    never removed, so a watertight mesh stays watertight.
    """
    from models.meshing.clean import nesting_depths
    from models.ops.topology import face_components

    faces = np.asarray(mesh.faces, np.int64)
    n_comp, labels = face_components(faces) if len(faces) else (0, np.zeros(0, np.int64))
    if n_comp < 2 or len(points) == 0:
        return mesh, 0
    v = np.asarray(mesh.vertices, np.float64)
    depths = nesting_depths(v, faces, labels, n_comp)
    if not depths.any():
        return mesh, 0
    seen = (
        np.asarray(KnnIndex(np.asarray(points, np.float64)).query(v, 1).dists, np.float64).reshape(-1)
        < radius
    )
    drop = np.zeros(n_comp, bool)
    for c in np.flatnonzero(depths > 0):
        used = np.unique(faces[labels == c])
        drop[c] = seen[used].mean() < min_seen_share
    if not drop.any():
        return mesh, 0
    kept = faces[~drop[labels]]
    used, remap = np.unique(kept, return_inverse=True)
    # per-vertex attributes (c2r3d's provenance) follow their vertices
    attributes = {name: np.asarray(values)[used] for name, values in mesh.vertex_attributes.items()}
    out = replace(
        mesh,
        vertices=v[used],
        faces=remap.reshape(-1, 3).astype(np.int64),
        vertex_normals=None,
        vertex_attributes=attributes,
    )
    return out, int(drop.sum())


def refine_to_observed(
    mesh: Mesh,
    points: Float[np.ndarray, "N 3"],
    normals: Float[np.ndarray, "N 3"],
    radius: float,
    config: RefineConfig = RefineConfig(),
) -> tuple[Mesh, dict]:
    """mesh, scan points with oriented unit normals (same frame), radius in that frame's units
    -> (the refined mesh; {"moved_share", "mean_move", "max_move", "iterations",
    "smooth_iterations", "dropped_enclosed"}). The faces stay unless ``drop_unseen_enclosed``
    removes a shell.
    """
    dropped = 0
    if config.drop_unseen_enclosed:
        mesh, dropped = drop_unseen_enclosed(mesh, points, radius)
    if config.smooth_iterations:
        from models.postprocess.smooth import SmoothConfig, taubin_smooth

        mesh, _ = taubin_smooth(mesh, SmoothConfig(iterations=config.smooth_iterations))
    extra = {"smooth_iterations": config.smooth_iterations, "dropped_enclosed": dropped}
    v = np.asarray(mesh.vertices, np.float64).copy()
    faces = np.asarray(mesh.faces, np.int64)
    pts = np.asarray(points, np.float64)
    nrm = np.asarray(normals, np.float64)
    if len(v) == 0 or len(pts) < config.min_agreeing:
        return mesh, {"moved_share": 0.0, "mean_move": 0.0, "max_move": 0.0, "iterations": 0, **extra}
    k = min(config.neighbours, len(pts))
    index = KnnIndex(pts)
    start = v.copy()
    moved = np.zeros(len(v), bool)
    for _ in range(config.iterations):
        vn = vertex_normals(v, faces)
        hit = index.query(v, k)
        d = np.asarray(hit.dists, np.float64).reshape(len(v), k)
        idx = np.asarray(hit.idx, np.int64).reshape(len(v), k)
        agree = (d < radius) & (np.einsum("vkc,vc->vk", nrm[idx], vn) > config.normal_agreement)
        sel = agree.sum(axis=1) >= config.min_agreeing
        if not sel.any():
            break
        # Gaussian weights on the distance, scaled by the min_agreeing-th agreeing point's: the
        # plane comes from the few nearest seen points, which keeps the bias of a flat fit to a
        # curved surface (~ spread^2 / 4R) small
        ds = np.where(agree[sel], d[sel], np.inf)
        scale = np.sort(ds, axis=1)[:, config.min_agreeing - 1 : config.min_agreeing] + 1e-12
        w = (agree[sel] * np.exp(-((d[sel] / scale) ** 2)))[..., None]  # (m, k, 1)
        centre = (pts[idx[sel]] * w).sum(axis=1) / w.sum(axis=1)
        plane_n = (nrm[idx[sel]] * w).sum(axis=1)
        plane_n /= np.linalg.norm(plane_n, axis=1, keepdims=True) + 1e-12
        offset = np.einsum("mc,mc->m", v[sel] - centre, plane_n)
        nearest = np.where(agree[sel], d[sel], np.inf).min(axis=1)
        # how far the vertex's foot on the plane is from the seen points: the move fades out at
        # the edge of the observed region, not with the size of the error it corrects
        along = np.sqrt(np.maximum(nearest**2 - offset**2, 0.0))
        fade = np.clip(1.0 - along / radius, 0.0, 1.0)
        v[sel] -= (offset * fade)[:, None] * plane_n
        moved |= sel
    shift = np.linalg.norm(v - start, axis=1)
    report = {
        "moved_share": float(moved.mean()),
        "mean_move": float(shift[moved].mean()) if moved.any() else 0.0,
        "max_move": float(shift.max()),
        "iterations": config.iterations,
        **extra,
    }
    # replace keeps a subclass's fields (c2r3d's completion record); the old normals are stale
    return replace(mesh, vertices=v, vertex_normals=None), report


__all__ = ["RefineConfig", "drop_unseen_enclosed", "refine_to_observed", "vertex_normals"]
