"""Occupancy -> mesh: dense and coarse-to-fine grids, marching cubes, clean-up."""

from models.meshing.clean import clean_mesh, drop_enclosed_cavities, is_watertight
from models.meshing.extract import (
    MeshingConfig,
    MeshingResult,
    Occupancy,
    extract_coarse_to_fine,
    extract_dense,
    marching_cubes,
)

__all__ = [
    "MeshingConfig",
    "MeshingResult",
    "Occupancy",
    "clean_mesh",
    "drop_enclosed_cavities",
    "extract_coarse_to_fine",
    "extract_dense",
    "is_watertight",
    "marching_cubes",
]
