"""How well a mesh explains the scan it was built from, with no reference mesh."""

from __future__ import annotations

import igl
import numpy as np
from jaxtyping import Float

from models.errors import InvalidInput
from models.metrics.compare import DEFAULT_TAUS, NORMALISERS, tau_key
from models.structures import Mesh


def input_fidelity(
    points: Float[np.ndarray, "N 3"],
    mesh: Mesh,
    taus: tuple[float, ...] = DEFAULT_TAUS,
    *,
    normalise: str = "unit_cube",
) -> dict:
    """Distances from every input point to the mesh surface: ``mean``, ``p95``, ``max`` and
    ``share_within@tau`` for each tau, plus ``scale`` (the length distances were divided by).

    points: (N, 3) in the mesh's frame and units. Distances are exact point-to-triangle
    distances (libigl ``point_mesh_squared_distance``, an AABB tree; ~1.4 s for 100k points
    against 20k faces), not a surface sample. ``normalise="unit_cube"`` divides them by the
    longest side of the POINTS' bounding box so the taus mean the same as in
    ``compare_meshes``; ``"none"`` keeps the units. Non-finite points are ignored.
    """
    if normalise not in NORMALISERS:
        raise InvalidInput(
            f"normalise must be one of {sorted(NORMALISERS)}, got {normalise!r}", code="invalid_option"
        )
    p = np.asarray(points, dtype=np.float64)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) == 0:
        raise InvalidInput("no finite input points", code="no_points")
    if len(mesh.faces) == 0:
        raise InvalidInput("the mesh has no faces", code="empty_mesh")
    _, length = NORMALISERS[normalise](p)
    length = length if length > 0 else 1.0
    sq, _, _ = igl.point_mesh_squared_distance(
        np.ascontiguousarray(p),
        np.ascontiguousarray(mesh.vertices, dtype=np.float64),
        np.ascontiguousarray(mesh.faces, dtype=np.int64),
    )
    d = np.sqrt(sq) / length
    out: dict[str, float | str] = {
        "mean": float(d.mean()),
        "p95": float(np.percentile(d, 95)),
        "max": float(d.max()),
        "points": int(len(p)),
    }
    for tau in taus:
        out[tau_key("share_within", tau)] = float((d <= tau).mean())
    out["normalise"] = normalise
    out["scale"] = float(length)
    return out
