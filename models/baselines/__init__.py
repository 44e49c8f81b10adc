"""Classical surface reconstruction baselines (registered as methods in ``models.registry``).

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

__all__ = [
    "AlphaConfig",
    "BallPivotingConfig",
    "PoissonConfig",
    "depth_for_resolution",
    "reconstruct_alpha",
    "reconstruct_ball_pivoting",
    "reconstruct_poisson",
    "reconstruct_poisson_hull",
]
