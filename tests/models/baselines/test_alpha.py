import numpy as np
import pytest

from models.baselines.alpha import AlphaConfig, reconstruct_alpha
from models.errors import ReconstructionFailed
from models.methods import MethodOptions, no_progress
from models.metrics import mesh_quality
from models.structures import PointCloud
from tests.models.baselines.conftest import sampled


def test_alpha_box_closes_at_a_small_alpha_with_the_right_volume(box, box_cloud):
    mesh = reconstruct_alpha(PointCloud(points=box_cloud.points), MethodOptions(), no_progress)
    quality = mesh_quality(mesh)
    assert quality["watertight"] and quality["components"] == 1
    assert quality["volume"] == pytest.approx(box.volume, rel=0.01)
    chosen = float(mesh.vertex_attributes["alpha"][0])
    assert chosen < max(AlphaConfig().alphas)


def test_alpha_sphere_is_watertight(sphere_cloud):
    mesh = reconstruct_alpha(sphere_cloud, MethodOptions(), no_progress)
    quality = mesh_quality(mesh)
    assert quality["watertight"]
    assert quality["volume"] == pytest.approx(4 / 3 * np.pi, rel=0.01)


def test_alpha_too_small_a_ladder_returns_the_open_result_honestly(box_cloud):
    # alpha 0.2 is below the box's half-thickness (0.25): the faces come out open or non-manifold
    mesh = reconstruct_alpha(box_cloud, MethodOptions(), no_progress, AlphaConfig(alphas=(0.2,)))
    quality = mesh_quality(mesh)
    assert not quality["watertight"]
    assert quality["boundary_edges"] > 0 or not quality["manifold"]


def test_alpha_fragmented_result_raises_reconstruction_failed(sphere):
    # on a sphere every alpha under its radius leaves only slivers: a degenerate result
    with pytest.raises(ReconstructionFailed, match="degenerate"):
        reconstruct_alpha(sampled(sphere, 5_000), MethodOptions(), no_progress, AlphaConfig(alphas=(0.2,)))


def test_alpha_flat_input_raises_reconstruction_failed():
    rng = np.random.default_rng(0)
    flat = np.c_[rng.uniform(-1, 1, (500, 2)), np.zeros(500)].astype(np.float32)
    with pytest.raises(ReconstructionFailed):
        reconstruct_alpha(PointCloud(points=flat), MethodOptions(), no_progress)


def test_alpha_fewer_than_four_points_raise_reconstruction_failed():
    with pytest.raises(ReconstructionFailed):
        reconstruct_alpha(PointCloud(points=np.eye(3, dtype=np.float32)), MethodOptions(), no_progress)
