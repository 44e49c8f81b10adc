"""Classical surface reconstruction baselines, registered as methods (see ``models.methods``).

Every comparison with the learned network runs them through the same loader, normaliser,
exporter and metrics (``models.pipeline``). Each receives a cloud in the unit sphere and returns
a mesh in that frame; those that need normals estimate them when the cloud has none.
"""

from __future__ import annotations

from models.baselines.alpha import AlphaConfig, reconstruct_alpha
from models.baselines.ball_pivoting import BallPivotingConfig, reconstruct_ball_pivoting
from models.baselines.poisson import (
    PoissonConfig,
    depth_for_resolution,
    reconstruct_poisson,
    reconstruct_poisson_hull,
)
from models.methods import MethodSpec

BASELINES: dict[str, MethodSpec] = {
    "poisson": MethodSpec(
        name="poisson",
        run=reconstruct_poisson,
        description="screened Poisson (open3d), octree depth log2(resolution), low-density vertices trimmed",
        needs_normals=True,
    ),
    "poisson-hull": MethodSpec(
        name="poisson-hull",
        run=reconstruct_poisson_hull,
        description="screened Poisson clipped by the scanners' depth hull: faces in space a scanner "
        "saw empty are removed (needs scanner poses; plain poisson without them)",
        needs_normals=True,
        uses_sight_lines=True,
    ),
    "ball-pivoting": MethodSpec(
        name="ball-pivoting",
        run=reconstruct_ball_pivoting,
        description="ball pivoting (open3d), radii 1.5/3/6 x point spacing; interpolates, leaves holes",
        needs_normals=True,
    ),
    "alpha": MethodSpec(
        name="alpha",
        run=reconstruct_alpha,
        description="alpha shapes (open3d), smallest alpha of a ladder that closes the surface",
        needs_normals=False,
    ),
}

__all__ = [
    "BASELINES",
    "AlphaConfig",
    "BallPivotingConfig",
    "PoissonConfig",
    "depth_for_resolution",
    "reconstruct_alpha",
    "reconstruct_ball_pivoting",
    "reconstruct_poisson",
    "reconstruct_poisson_hull",
]
