"""Units and frame handling for exports.

glTF is in metres by definition and our USD stages declare ``metersPerUnit = 1``, so meshes
are scaled to metres for those formats (exactly: one multiplication by
``METRES_PER_UNIT[units]`` in float64) and the original unit is recorded in the metadata.
PLY, OBJ and STL have no unit field; they keep the scan's own units (what CAD and metrology
tools expect) and state them in a header comment.

The scan's frame is kept unless ``center=True``. glTF positions and USD points are float32;
when a mesh sits far from the origin (georeferenced scans), the writers put a float64 origin
into the node / Xform translation and store vertices relative to it, so the frame is kept
without losing float32 precision.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from models.structures import METRES_PER_UNIT, Mesh

#: vertex attributes that are lengths and scale with the geometry
LENGTH_ATTRIBUTES: frozenset[str] = frozenset({"distance_to_scan"})


def scale_to_metres(mesh: Mesh) -> tuple[Mesh, float]:
    """``mesh`` in metres and the factor used (1.0 for ``m`` and for ``unknown``)."""
    if mesh.units in ("m", "unknown"):
        # "unknown" is taken as metres (factor 1); the metadata says the unit was unknown
        return mesh, 1.0
    factor = METRES_PER_UNIT[mesh.units]
    attributes = {
        name: (np.asarray(values, dtype=np.float64) * factor if name in LENGTH_ATTRIBUTES else values)
        for name, values in mesh.vertex_attributes.items()
    }
    scaled = replace(
        mesh,
        vertices=np.asarray(mesh.vertices, dtype=np.float64) * factor,
        vertex_attributes=attributes,
        units="m",
    )
    return scaled, factor


def float32_origin(vertices: np.ndarray) -> np.ndarray:
    """(3,) float64 origin to subtract before storing ``vertices`` (V, 3) as float32.

    Zero unless the mesh lies more than 100 extents away from the origin, where float32 would
    keep fewer than ~5 significant digits of the shape itself.
    """
    if len(vertices) == 0:
        return np.zeros(3)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    extent = float(np.linalg.norm(hi - lo))
    if float(np.abs(vertices).max()) <= 100.0 * max(extent, 1e-12):
        return np.zeros(3)
    return (lo + hi) / 2.0
