"""Uniform random samples on a mesh surface (area-weighted), deterministic by seed."""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from models.errors import InvalidInput
from models.ops.topology import face_areas
from models.structures import Mesh


def sample_surface(
    mesh: Mesh, n: int, seed: int = 0
) -> tuple[Float[np.ndarray, "n 3"], Float[np.ndarray, "n 3"]]:
    """``n`` points uniformly distributed over the surface area of ``mesh`` and the unit normals
    of the faces they lie on.

    Returns ``(points (n, 3) float64, normals (n, 3) float64)``; normals follow the face winding
    (outward for a counter-clockwise mesh). Raises ``InvalidInput(code="empty_mesh")`` when the
    mesh has no face of positive area.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    areas = face_areas(v, f) if len(f) else np.zeros(0)
    total = float(areas.sum())
    if not total > 0:
        raise InvalidInput("the mesh has no surface to sample", code="empty_mesh")
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(areas)
    face = np.minimum(np.searchsorted(cdf, rng.uniform(0, cdf[-1], n), side="right"), len(f) - 1)
    # uniform barycentric coordinates by folding the unit square onto the triangle
    u, w = rng.uniform(size=(2, n))
    fold = u + w > 1
    u[fold], w[fold] = 1 - u[fold], 1 - w[fold]
    a, b, c = v[f[face, 0]], v[f[face, 1]], v[f[face, 2]]
    points = a + u[:, None] * (b - a) + w[:, None] * (c - a)
    normals = np.cross(b - a, c - a)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return points, normals
