"""Taubin smoothing that keeps the enclosed volume.

Marching cubes leaves a staircase of grid-sized steps; Taubin's lambda|mu filter (a shrinking
Laplacian step followed by an inflating one) removes them without the shrinkage of plain
Laplacian smoothing. The small residual volume change is then removed exactly by scaling about
the volume centroid, so a part's mass stays what the scan implied.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import trimesh

from models.errors import InvalidInput
from models.structures import Mesh


@dataclass(frozen=True)
class SmoothConfig:
    """Taubin filter parameters (Taubin 1995)."""

    iterations: int = 0
    """lambda|mu passes; 0 switches smoothing off"""
    lamb: float = 0.5
    """shrinking step size (0 < lamb < -mu)"""
    mu: float = -0.53
    """inflating step size; |mu| slightly above lamb gives a low-pass filter"""
    keep_volume: bool = True
    """rescale about the volume centroid so a watertight mesh keeps its volume exactly"""


def taubin_smooth(mesh: Mesh, config: SmoothConfig = SmoothConfig()) -> tuple[Mesh, dict]:
    """Smooth ``mesh`` (vertices (V, 3) float64, faces (F, 3)); the connectivity is unchanged.

    Returns the new mesh (same vertex order, so ``vertex_attributes`` stay valid) and a report:
    iterations, volume before / after the filter and after the correction (None when the mesh
    is not watertight, in which case no volume correction is possible).
    """
    if config.iterations < 0:
        raise InvalidInput(f"smooth iterations must be >= 0, got {config.iterations}", code="invalid_option")
    if not (0 < config.lamb < -config.mu):
        raise InvalidInput("Taubin needs 0 < lamb < -mu", code="invalid_option")
    report: dict = {
        "iterations": config.iterations,
        "volume_before": None,
        "volume_filtered": None,
        "volume_after": None,
    }
    if config.iterations == 0 or len(mesh.faces) == 0:
        return mesh, report
    tm = trimesh.Trimesh(np.array(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), process=False)
    watertight = tm.is_watertight
    before = float(tm.volume) if watertight else None
    # trimesh's nu is |mu|; it works in place on tm.vertices
    trimesh.smoothing.filter_taubin(tm, lamb=config.lamb, nu=-config.mu, iterations=config.iterations)
    vertices = np.asarray(tm.vertices, dtype=np.float64)
    if before is not None:  # the mesh is watertight
        filtered = float(tm.volume)
        report["volume_before"], report["volume_filtered"] = before, filtered
        if config.keep_volume and filtered > 0:
            # scale about the smoothed mesh's own centroid so the correction does not move it
            centroid = tm.center_mass
            s = (before / filtered) ** (1.0 / 3.0)
            vertices = (vertices - centroid) * s + centroid
            filtered = float(trimesh.Trimesh(vertices, tm.faces, process=False).volume)
        report["volume_after"] = filtered
    return replace(mesh, vertices=vertices, vertex_normals=None), report
