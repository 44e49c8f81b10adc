"""Mesh metrics: reference-based (Occupancy Networks conventions), quality, input fidelity."""

from models.metrics.compare import DEFAULT_TAUS, compare_meshes, volumetric_iou, winding_inside
from models.metrics.fidelity import input_fidelity
from models.metrics.quality import mesh_quality
from models.metrics.sampling import sample_surface

__all__ = [
    "DEFAULT_TAUS",
    "compare_meshes",
    "input_fidelity",
    "mesh_quality",
    "sample_surface",
    "volumetric_iou",
    "winding_inside",
]
