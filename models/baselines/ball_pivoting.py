"""Ball pivoting (Bernardini et al. 1999, open3d 0.20).

A ball rolled over the oriented points lays a triangle wherever it touches three of them without
falling through. It interpolates the points exactly (no smoothing, no invented surface), so it
leaves holes wherever the scan is sparser than the largest ball: its meshes are rarely
watertight, and the pipeline's ``mesh_quality`` says so. The radii scale with the cloud's own
point spacing; ``GridOptions.resolution`` does not apply to this method.
"""

from __future__ import annotations

from dataclasses import dataclass

import open3d as o3d

from models.baselines._open3d import QUIET, checked_mesh, mean_spacing, to_o3d_cloud, with_normals
from models.methods import MethodOptions, ProgressFn
from models.structures import Mesh, PointCloud


@dataclass(frozen=True)
class BallPivotingConfig:
    """Settings of the ball-pivoting baseline."""

    radius_factors: tuple[float, ...] = (1.5, 3.0, 6.0)
    """ball radii as multiples of the mean nearest-neighbour spacing, tried smallest first"""
    normal_k: int = 16
    """neighbours for PCA normals when the cloud has none"""


def reconstruct_ball_pivoting(
    cloud: PointCloud,
    params: MethodOptions,
    progress: ProgressFn,
    config: BallPivotingConfig = BallPivotingConfig(),
) -> Mesh:
    """cloud: points (N, 3) in the unit sphere (normals estimated when absent) -> mesh whose
    vertices are input points. Raises ReconstructionFailed on an empty result.
    """
    cloud = with_normals(cloud, k=config.normal_k)
    spacing = mean_spacing(cloud.points)
    progress("ball-pivoting", 0.1)
    radii = o3d.utility.DoubleVector([f * spacing for f in config.radius_factors])
    with o3d.utility.VerbosityContextManager(QUIET):
        mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(to_o3d_cloud(cloud), radii)
    progress("ball-pivoting", 1.0)
    return checked_mesh(mesh, "ball-pivoting", cloud.units, cloud.points)
