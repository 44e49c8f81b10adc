import contextlib

import numpy as np
import pytest

from models.errors import WeightsUnavailable
from models.methods import NetworkOptions
from models.nets.occupancy_method import (
    NetworkOccupancy,
    clear_network_cache,
    get_networks,
    meshing_config,
    reconstruct_network,
    resample,
)
from models.structures import Mesh, PointCloud

from .conftest import sphere_points


def test_network_methods_registry_asks_for_normals_to_anchor_to():
    from models.registry import METHODS

    spec = METHODS["c2r3d-nocomplete"]
    assert spec.learned and spec.needs_normals and spec.name == "c2r3d-nocomplete"


def test_resample_gives_exact_count():
    p = sphere_points(500, 0)
    assert resample(p, 256, 0).shape == (256, 3)
    up = resample(p[:100], 256, 0)
    assert up.shape == (256, 3) and len(np.unique(up, axis=0)) == 100


def test_meshing_config_is_coarse_to_fine_compatible():
    assert meshing_config(128, 1000).base_resolution == 32
    assert meshing_config(96, 1000).base_resolution == 48
    assert meshing_config(100, 1000).base_resolution == 50


def test_get_networks_loads_once(tiny_weights):
    a = get_networks("cpu", tiny_weights)
    assert get_networks("cpu", tiny_weights) is a


def test_missing_weights_raise_weights_unavailable(tmp_path):
    clear_network_cache()
    cloud = PointCloud(sphere_points(300, 0))
    with pytest.raises(WeightsUnavailable):
        reconstruct_network(cloud, NetworkOptions(resolution=32), checkpoint_dir=tmp_path)


def test_network_occupancy_is_frame_consistent(tiny_weights):
    net = get_networks("cpu", tiny_weights).occupancy
    p = sphere_points(256, 1)
    q = np.random.default_rng(0).uniform(-1, 1, (50, 3)).astype(np.float32)
    a = NetworkOccupancy(net, p)(q)
    # the same cloud shifted and scaled, queried at the same shifted points, gives the same field
    b = NetworkOccupancy(net, p * 0.5 + 0.25)(q * 0.5 + 0.25)
    assert a.shape == (50,) and np.all((a >= 0) & (a <= 1))
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_decoder_pass_size_does_not_change_the_field(tiny_weights):
    from models.nets.occupancy_method import InferenceConfig

    net = get_networks("cpu", tiny_weights).occupancy
    p = sphere_points(256, 2)
    q = np.random.default_rng(1).uniform(-1, 1, (103, 3)).astype(np.float32)
    one_pass = NetworkOccupancy(net, p, config=InferenceConfig(decode_chunk=65_536))(q)
    # 103 queries in passes of 10 (the last one short), with kd-tree calls of 40
    small = NetworkOccupancy(net, p, config=InferenceConfig(query_chunk=40, decode_chunk=10))(q)
    np.testing.assert_allclose(small, one_pass, atol=1e-6)
    with_bf16 = NetworkOccupancy(net, p, config=InferenceConfig(half_precision_on_cpu=True))(q)
    assert with_bf16.dtype == np.float32 and np.abs(with_bf16 - one_pass).max() < 0.05


def test_reconstruct_network_runs_end_to_end(tiny_weights):
    # an untrained net: the surface is arbitrary, but the run must give a mesh or a typed failure
    cloud = PointCloud(sphere_points(400, 2))
    from models.errors import ReconstructionFailed

    try:
        mesh = reconstruct_network(cloud, NetworkOptions(resolution=32), checkpoint_dir=tiny_weights).mesh
    except ReconstructionFailed:
        return
    assert isinstance(mesh, Mesh) and mesh.vertices.shape[1] == 3


def test_ablation_methods_are_registered_with_their_own_weights():
    from models.nets.occupancy_method import ABLATION_DIR
    from models.registry import METHODS

    for flag in ("no_dc", "no_lsa", "no_ba"):
        spec = METHODS[f"ablation-{flag}"]
        assert spec.learned and spec.run.resolve().keywords == {"flag": flag}
        assert (ABLATION_DIR / flag / "occupancy.json").is_file()


def test_view_transforms_start_with_identity_and_are_orthogonal_with_mirrors():
    from models.nets.occupancy_method import view_transforms

    views = view_transforms(4, seed=3)
    assert len(views) == 4
    np.testing.assert_array_equal(views[0], np.eye(3))
    for t in views:
        np.testing.assert_allclose(t @ t.T, np.eye(3), atol=1e-12)
    # odd views mirror (det -1), even ones rotate; the same seed gives the same views
    assert [round(float(np.linalg.det(t))) for t in views] == [1, -1, 1, -1]
    np.testing.assert_array_equal(view_transforms(4, seed=3)[2], views[2])
    assert not np.allclose(view_transforms(4, seed=4)[2], views[2])


def test_a_view_transform_is_the_same_field_as_rotating_the_input(tiny_weights):
    from models.nets.occupancy_method import view_transforms

    net = get_networks("cpu", tiny_weights).occupancy
    p = sphere_points(256, 3) * np.array([1.0, 0.6, 0.4], np.float32)
    q = np.random.default_rng(2).uniform(-1, 1, (60, 3)).astype(np.float32)
    rotation = view_transforms(3, seed=0)[2]
    viewed = NetworkOccupancy(net, p, transform=rotation)(q)
    rotated = NetworkOccupancy(net, (p @ rotation.T).astype(np.float32))((q @ rotation.T).astype(np.float32))
    np.testing.assert_allclose(viewed, rotated, atol=1e-4)
    # and differs from the untransformed field (an untrained net is not rotation invariant)
    assert np.abs(viewed - NetworkOccupancy(net, p)(q)).max() > 1e-3


def test_network_field_averages_its_views(tiny_weights):
    from models.nets.occupancy_method import (
        AveragedOccupancy,
        InferenceConfig,
        network_field,
        view_transforms,
    )

    net = get_networks("cpu", tiny_weights).occupancy
    p = sphere_points(300, 4)
    q = np.random.default_rng(3).uniform(-1, 1, (40, 3)).astype(np.float32)
    single = network_field(net, p, 256, seed=5, config=InferenceConfig(views=1))
    assert isinstance(single, NetworkOccupancy)
    field = network_field(net, p, 256, seed=5, config=InferenceConfig(views=3))
    assert isinstance(field, AveragedOccupancy) and len(field.fields) == 3
    by_hand = [
        NetworkOccupancy(net, resample(p, 256, 5 + i), transform=t)(q)
        for i, t in enumerate(view_transforms(3, 5))
    ]
    np.testing.assert_allclose(field(q), np.mean(by_hand, axis=0), atol=1e-6)
    np.testing.assert_allclose(single(q), by_hand[0], atol=1e-6)
    assert field.queries == 3 * len(q)


@pytest.mark.parametrize("views", [0, 17])
def test_views_out_of_range_are_invalid_input(views):
    from models.errors import InvalidInput
    from models.nets.occupancy_method import InferenceConfig

    with pytest.raises(InvalidInput):
        InferenceConfig(views=views)


def test_reconstruct_network_takes_the_callers_views(tiny_weights, monkeypatch):
    import models.nets.occupancy_method as methods
    from models.nets.occupancy_method import InferenceConfig

    seen = []
    original = methods.network_field

    def spy(*args, **kwargs):
        field = original(*args, **kwargs)
        seen.append(len(getattr(field, "fields", [field])))
        return field

    monkeypatch.setattr(methods, "network_field", spy)
    cloud = PointCloud(sphere_points(400, 2))
    from models.errors import ReconstructionFailed

    for views in (None, 3):
        with contextlib.suppress(ReconstructionFailed):
            reconstruct_network(
                cloud, NetworkOptions(resolution=16, views=views), checkpoint_dir=tiny_weights
            )
    assert seen == [InferenceConfig().views, 3]
