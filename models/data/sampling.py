"""Ground-truth samples of a watertight mesh: surface points with normals and occupancy labels.

Occupancy follows Occupancy Networks / POCO: a share of points uniform in the padded bounding box
and the rest near the surface (surface samples plus isotropic Gaussian offsets at two scales).
Labels come from ``trimesh``'s ray-parity inside test accelerated by embree (``mesh.contains``),
which is exact for the watertight, consistently wound parts made here and an order of magnitude
faster on this machine than libigl's fast winding number (``bench/data_speed.py`` times both on
the same 100k queries and records their agreement); ``winding_inside`` is kept as the
independent reference the tests compare against.
"""

from __future__ import annotations

from typing import cast

import igl
import numpy as np
import trimesh

#: default near-surface offset scales, as fractions of the largest bounding-box extent
NEAR_SIGMAS: tuple[float, float] = (0.005, 0.02)


def surface_samples(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform samples on the surface.

    Returns points (n, 3) float32 in the mesh's units and normals (n, 3) float32 unit face normals
    (outward for a consistently wound closed mesh). Deterministic by ``seed``.
    """
    rng = np.random.default_rng(seed)
    area = mesh.area_faces
    face = rng.choice(len(area), size=n, p=area / area.sum())
    tri = mesh.triangles[face]
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return pts.astype(np.float32), mesh.face_normals[face].astype(np.float32)


def inside(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(M,) bool: ray-parity inside test (embree), for a watertight mesh."""
    q = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if len(q) == 0:
        return np.zeros(0, dtype=bool)
    return np.asarray(mesh.contains(q), dtype=bool)


def winding_inside(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(M,) bool: generalised winding number > 0.5 (libigl, strict float64/int64 dtypes)."""
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    q = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if len(q) == 0:
        return np.zeros(0, dtype=bool)
    return igl.fast_winding_number(v, f, q) > 0.5


def occupancy_samples(
    mesh: trimesh.Trimesh,
    n_uniform: int,
    n_near: int,
    sigma: float | tuple[float, ...] = NEAR_SIGMAS,
    seed: int = 0,
    padding: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy samples: points (n_uniform + n_near, 3) float32 and inside (M,) bool.

    Order: ``n_uniform`` points uniform in the bounding box padded by ``padding`` x the largest
    extent on every side, then ``n_near`` near-surface points split evenly between the scales in
    ``sigma`` (each a fraction of the largest extent; offsets are isotropic Gaussian around
    area-uniform surface samples), the first scale first.
    """
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    extent = float((hi - lo).max())
    pad = padding * extent
    uni = rng.uniform(lo - pad, hi + pad, size=(n_uniform, 3))
    # np.isscalar, not isinstance(float): a numpy float32 is one scale too; the casts name each branch
    sigmas = (cast(float, sigma),) if np.isscalar(sigma) else tuple(cast(tuple[float, ...], sigma))
    counts = [n_near // len(sigmas) + (1 if i < n_near % len(sigmas) else 0) for i in range(len(sigmas))]
    surf, _ = surface_samples(mesh, n_near, int(rng.integers(2**31)))
    near, start = [], 0
    for s, c in zip(sigmas, counts):
        near.append(surf[start : start + c] + rng.standard_normal((c, 3)) * (s * extent))
        start += c
    pts = np.concatenate([uni, *near]).astype(np.float32)
    return pts, inside(mesh, pts)
