import numpy as np
import pytest

from models.baselines.ball_pivoting import BallPivotingConfig, reconstruct_ball_pivoting
from models.errors import ReconstructionFailed
from models.methods import MethodOptions, no_progress
from models.metrics import compare_meshes, mesh_quality
from models.structures import PointCloud
from tests.models.baselines.conftest import as_mesh, sampled


def test_ball_pivoting_sphere_interpolates_the_points_and_covers_the_surface(sphere, sphere_cloud):
    mesh = reconstruct_ball_pivoting(sphere_cloud, MethodOptions(), no_progress)
    quality = mesh_quality(mesh)
    assert quality["components"] == 1
    assert quality["area"] == pytest.approx(4 * np.pi, rel=0.02)
    # ball pivoting only connects input points: every vertex lies on the sampled sphere
    assert np.abs(np.linalg.norm(mesh.vertices, axis=1) - 1.0).max() < 1e-3
    assert compare_meshes(mesh, as_mesh(sphere), n_samples=20_000, iou_points=0)["chamfer_l1"] < 0.008


def test_ball_pivoting_estimates_normals_when_the_scan_has_none(box):
    mesh = reconstruct_ball_pivoting(sampled(box, 5_000, normals=False), MethodOptions(), no_progress)
    assert mesh_quality(mesh)["area"] == pytest.approx(2 * (1.2 * 0.8 + 1.2 * 0.5 + 0.8 * 0.5), rel=0.1)


def test_ball_pivoting_too_small_a_ball_raises_reconstruction_failed(sphere):
    cloud = sampled(sphere, 2_000)
    with pytest.raises(ReconstructionFailed, match="empty"):
        reconstruct_ball_pivoting(
            cloud, MethodOptions(), no_progress, BallPivotingConfig(radius_factors=(0.01,))
        )


def test_ball_pivoting_identical_points_raise_reconstruction_failed():
    cloud = PointCloud(points=np.ones((50, 3), np.float32), normals=np.tile(np.float32([0, 0, 1]), (50, 1)))
    with pytest.raises(ReconstructionFailed):
        reconstruct_ball_pivoting(cloud, MethodOptions(), no_progress)
