"""Observed or inferred: per-vertex provenance of a reconstructed mesh.

Every vertex gets ``distance_to_scan`` (distance to the nearest observed scan point, in the
SCAN's units, so the exporters' metre conversion of that attribute applies) and ``observed``
(uint8: 1 when that distance is at most ``tau``, 0 when the surface there was inferred by
completion or by the occupancy network's prior). ``tau`` adapts to the scan's sampling:
``max(min_tau, tau_factor x median nearest-neighbour spacing)`` (3x: random and grazing
sampling leaves gaps well above the median spacing) of the observed points, because a
mesh vertex between two scan points of a sparse scan is still observed surface.

``provenance_summary`` reports the observed share of the surface, area-weighted (each vertex
carries a third of the area of its faces) and by vertex count.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from jaxtyping import Float

from models.ops.knn import knn
from models.structures import Mesh


@dataclass(frozen=True)
class ProvenanceConfig:
    """When a vertex counts as observed."""

    tau_factor: float = 3.0
    """tau = this x the median scan point spacing ..."""
    min_tau: float = 0.01
    """... but at least this, in unit-sphere units (0.5 % of the sphere's diameter)"""


def observed_tau(observed: Float[np.ndarray, "N 3"], config: ProvenanceConfig = ProvenanceConfig()) -> float:
    """The distance (units of ``observed``) within which a vertex counts as observed."""
    p = np.asarray(observed, dtype=np.float32)
    if len(p) < 2:
        return config.min_tau
    spacing = knn(p, p, 2).dists[:, 1]
    return float(max(config.min_tau, config.tau_factor * float(np.median(spacing))))


def annotate(
    mesh: Mesh,
    observed: Float[np.ndarray, "N 3"],
    scale: float = 1.0,
    config: ProvenanceConfig = ProvenanceConfig(),
) -> Mesh:
    """``mesh`` and ``observed`` in the same (unit-sphere) frame -> ``mesh`` with vertex attributes
    ``distance_to_scan`` (V,) float32 in scan units (unit distance / ``scale``, the pipeline's
    normalisation scale) and ``observed`` (V,) uint8.
    """
    tau = observed_tau(observed, config)
    if len(mesh.vertices) == 0:
        d = np.zeros(0, dtype=np.float32)
    else:
        d = knn(np.asarray(mesh.vertices, np.float32), np.asarray(observed, np.float32), 1).dists[:, 0]
    attributes = {
        **mesh.vertex_attributes,
        "distance_to_scan": (d / scale).astype(np.float32),
        "observed": (d <= tau).astype(np.uint8),
    }
    return replace(mesh, vertex_attributes=attributes)


def vertex_areas(mesh: Mesh) -> np.ndarray:
    """(V,) float64: a third of the area of every face around each vertex."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    out = np.zeros(len(v))
    for i in range(3):
        np.add.at(out, f[:, i], area / 3.0)
    return out


def provenance_summary(mesh: Mesh) -> dict | None:
    """``{"observed_surface_share", "observed_vertex_share", "max_distance_to_scan"}`` for a mesh
    annotated by ``annotate``; None when it carries no provenance.
    """
    flags = mesh.vertex_attributes.get("observed")
    if flags is None or len(mesh.vertices) == 0:
        return None
    flags = np.asarray(flags).astype(bool)
    areas = vertex_areas(mesh)
    total = float(areas.sum())
    return {
        "observed_surface_share": float(areas[flags].sum() / total) if total > 0 else None,
        "observed_vertex_share": float(flags.mean()),
        "max_distance_to_scan": float(np.max(mesh.vertex_attributes["distance_to_scan"])),
    }


__all__ = ["ProvenanceConfig", "annotate", "observed_tau", "provenance_summary", "vertex_areas"]
