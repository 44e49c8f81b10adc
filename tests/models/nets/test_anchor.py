"""Scan anchoring: near the observed points the scan's field decides, far from them the
network's; ``auto`` leaves noisy scans to the network; the learned methods report it.
"""

from __future__ import annotations

import numpy as np
import pytest

from models.errors import InvalidInput, ReconstructionFailed
from models.meshing import MeshingConfig, extract_coarse_to_fine
from models.methods import MethodResult, NetworkOptions, check_anchor
from models.nets.anchor import AnchorConfig, AnchoredOccupancy, anchored_field, should_anchor
from models.nets.occupancy_method import reconstruct_network
from models.structures import PointCloud


def _sphere_scan(n: int, radius: float = 0.8, half: bool = False, noise: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if half:
        d = d[d[:, 0] > 0]
    p = d * radius + (rng.normal(scale=noise, size=d.shape) if noise else 0.0)
    return p.astype(np.float32), d.astype(np.float32)


class _Ball:
    """A stand-in network: occupancy of a ball of ``radius``, soft over 0.02; counts queries."""

    def __init__(self, radius: float):
        self.radius, self.queries = radius, 0

    def __call__(self, q):
        self.queries += len(q)
        r = np.linalg.norm(q, axis=1)
        return (1.0 / (1.0 + np.exp((r - self.radius) / 0.02))).astype(np.float32)


def test_the_weight_is_one_near_the_scan_zero_far_from_it_and_linear_between():
    points, normals = _sphere_scan(4000)
    field = AnchoredOccupancy(_Ball(0.5), points, normals, near=0.05, far=0.15, level=0.5)
    q = np.array([[0.8, 0, 0], [0.7, 0, 0], [0.5, 0, 0], [0, 0, 0]], np.float32)
    w = field.weight(q)
    assert w[0] == pytest.approx(1.0) and w[3] == 0.0 and w[2] == 0.0
    assert w[1] == pytest.approx((0.15 - 0.1) / 0.1, abs=0.05)


def test_the_seen_half_follows_the_scan_and_the_unseen_half_the_network():
    # the network thinks the ball has radius 0.7; the scanner saw the +x half of one of 0.8
    points, normals = _sphere_scan(8000, radius=0.8, half=True)
    network = _Ball(0.7)
    config = MeshingConfig(resolution=64, base_resolution=32, level=0.4)
    cell = 2 * config.half_extent / config.resolution
    field = anchored_field(network, points, normals, cell, level=0.4)
    mesh = extract_coarse_to_fine(field, config).mesh
    r = np.linalg.norm(mesh.vertices, axis=1)
    seen = mesh.vertices[:, 0] > 0.3
    unseen = mesh.vertices[:, 0] < -0.3
    assert np.abs(r[seen] - 0.8).mean() < 0.01
    assert np.abs(r[unseen] - 0.7).mean() < 0.02
    # where the scan's field alone decides, the network was not asked
    assert field.queries == network.queries < mesh_queries(config)


def mesh_queries(config: MeshingConfig) -> int:
    """Queries the same extraction sends to the network alone."""
    network = _Ball(0.75)
    extract_coarse_to_fine(network, config)
    return network.queries


def test_auto_anchors_a_clean_scan_and_leaves_a_noisy_one_to_the_network():
    clean, normals = _sphere_scan(6000)
    noisy, noisy_normals = _sphere_scan(6000, noise=0.02)
    config = AnchorConfig()
    anchored, report = should_anchor("auto", clean, normals, config)
    assert anchored and report["noise_estimate"] < config.max_noise
    anchored, report = should_anchor("auto", noisy, noisy_normals, config)
    assert not anchored and report["noise_estimate"] >= config.max_noise
    assert should_anchor("on", noisy, noisy_normals, config)[0]
    assert not should_anchor("off", clean, normals, config)[0]
    assert not should_anchor("on", clean, None, config)[0]  # no normals: nothing to anchor to


def test_auto_measures_the_noise_per_view_so_a_thin_wall_seen_from_both_sides_is_anchored():
    # both faces of a wall 0.4 point spacings thick, each seen by its own scanner view
    g = (np.stack(np.meshgrid(np.arange(60), np.arange(60), indexing="ij"), -1).reshape(-1, 2) + 0.5) / 60
    face = np.column_stack([g, np.zeros(len(g))]).astype(np.float32)
    points = np.concatenate([face, face + np.float32([0.5 / 60, 0.5 / 60, 0.4 / 60])])
    normals = np.tile(np.float32([0, 0, 1]), (len(points), 1))
    views = np.repeat(np.int32([0, 1]), len(face))
    config = AnchorConfig(max_noise=0.1)
    assert not should_anchor("auto", points, normals, config)[0]  # merged, the two faces read as noise
    anchored, report = should_anchor("auto", points, normals, config, views)
    assert anchored and report["noise_estimate"] < 1e-3


def test_anchor_modes_and_bounds_are_checked():
    with pytest.raises(InvalidInput, match="anchor"):
        check_anchor("sometimes")
    with pytest.raises(ValueError):
        AnchorConfig(near=4.0, far=2.0)
    from models.pipeline import ReconstructOptions

    with pytest.raises(InvalidInput, match="anchor"):
        ReconstructOptions(anchor="always")


@pytest.mark.parametrize("mode", ["auto", "off"])
def test_reconstruct_network_reports_its_views_queries_and_anchor(tiny_weights, mode):
    points, normals = _sphere_scan(3000)
    cloud = PointCloud(points, normals=normals)
    params = NetworkOptions(resolution=32, anchor=mode, views=1)
    try:
        result = reconstruct_network(cloud, params, checkpoint_dir=tiny_weights)
    except ReconstructionFailed:  # the untrained network alone may have no surface at all
        assert mode == "off"
        return
    assert isinstance(result, MethodResult) and result.completed is None
    mesh, info = result.mesh, result.report["inference"]
    assert info["views"] == 1 and info["queries"] > 0
    assert info["anchor"]["mode"] == mode and info["anchor"]["anchored"] is (mode == "auto")
    if mode == "auto":
        # an untrained network's surface is arbitrary; where the scan saw it, the mesh is the scan's
        r = np.linalg.norm(mesh.vertices, axis=1)
        assert np.median(np.abs(r - 0.8)) < 0.01
