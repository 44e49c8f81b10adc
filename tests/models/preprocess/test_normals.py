import time

import numpy as np
import pytest

from models.errors import InvalidInput
from models.preprocess import estimate_normals, noise_estimate, view_noise_estimate
from models.structures import PointCloud


def _sphere(n, seed=0):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return (v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32)


def _torus(n, seed=0, big=0.7, small=0.25):
    u, v = np.random.default_rng(seed).uniform(0, 2 * np.pi, size=(2, n))
    ring = big + small * np.cos(v)
    p = np.stack([ring * np.cos(u), ring * np.sin(u), small * np.sin(v)], axis=1)
    normal = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], axis=1)
    return p.astype(np.float32), normal


def test_estimate_normals_sphere_points_outward_without_scanner():
    p = _sphere(5000)
    out = estimate_normals(PointCloud(p + [3.0, -1.0, 2.0]), k=16)
    dots = np.einsum("ij,ij->i", out.normals, p)
    assert out.normals.dtype == np.float32
    assert (dots > 0.95).mean() > 0.99


def test_estimate_normals_torus_consistent_outward():
    p, true_n = _torus(20_000)
    out = estimate_normals(PointCloud(p))
    assert (np.einsum("ij,ij->i", out.normals, true_n) > 0.9).mean() > 0.99


def test_estimate_normals_face_their_scanner():
    rng = np.random.default_rng(0)
    # a floor patch seen from above and a ceiling patch seen from below: "outward" from the
    # centroid would flip one of them; the scanner must win
    floor = np.c_[rng.uniform(-1, 1, (500, 2)), np.zeros(500)]
    ceiling = np.c_[rng.uniform(-1, 1, (500, 2)), np.full(500, 3.0)]
    p = np.concatenate([floor, ceiling]).astype(np.float32)
    scanners = np.array([[0, 0, 1.5]], dtype=np.float32)
    out = estimate_normals(PointCloud(p, scanner_positions=scanners))
    assert (out.normals[:500, 2] > 0.99).all()
    assert (out.normals[500:, 2] < -0.99).all()
    # per-point scan index: a scanner under the floor sees the floor from below
    two = np.array([[0, 0, 1.5], [0, 0, -5.0]], dtype=np.float32)
    idx = np.r_[np.ones(500), np.zeros(500)].astype(np.int32)
    out = estimate_normals(PointCloud(p, scanner_positions=two, scan_index=idx))
    assert (out.normals[:500, 2] < -0.99).all()


def test_estimate_normals_100k_points_in_a_few_seconds():
    p, true_n = _torus(100_000, seed=1)
    t = time.perf_counter()
    out = estimate_normals(PointCloud(p))
    elapsed = time.perf_counter() - t
    assert (np.einsum("ij,ij->i", out.normals, true_n) > 0).mean() > 0.99
    assert elapsed < 8.0  # ~1.7 s measured on the 2-core machine; headroom for a shared CPU


def test_estimate_normals_needs_three_points():
    with pytest.raises(InvalidInput) as info:
        estimate_normals(PointCloud(np.zeros((2, 3), np.float32)))
    assert info.value.code == "too_few_points"


def _grid_plane(side: int, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    """A side x side grid on z = 0 with spacing 1 / side, plus Gaussian z noise."""
    g = (
        np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1).reshape(-1, 2) + 0.5
    ) / side
    z = np.random.default_rng(seed).normal(scale=noise, size=len(g)) if noise else np.zeros(len(g))
    return np.column_stack([g, z]).astype(np.float32)


def test_noise_estimate_is_zero_on_a_plane_and_grows_with_ranging_noise():
    flat = noise_estimate(_grid_plane(60))
    noisy = noise_estimate(_grid_plane(60, noise=0.5 / 60))
    assert flat < 1e-3
    assert noisy > 0.2 > flat


def _thin_wall(side: int = 60, thickness_spacings: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """Both faces of a wall thinner than the point spacing, each face from its own view."""
    face = _grid_plane(side)
    back = face + np.float32([0.5 / side, 0.5 / side, thickness_spacings / side])
    return np.concatenate([face, back]), np.repeat(np.int32([0, 1]), len(face))


def test_view_noise_estimate_does_not_read_a_thin_wall_seen_from_both_sides_as_noise():
    points, views = _thin_wall()
    merged = noise_estimate(points)
    per_view = view_noise_estimate(points, views)
    assert merged > 0.1  # both faces in one neighbourhood
    assert per_view < 1e-3


def test_view_noise_estimate_still_sees_ranging_noise_in_each_view():
    a, b = _grid_plane(60, noise=0.5 / 60, seed=1), _grid_plane(60, noise=0.5 / 60, seed=2)
    points = np.concatenate([a, b + np.float32([0, 0, 1])])
    views = np.repeat(np.int32([0, 1]), len(a))
    assert view_noise_estimate(points, views) == pytest.approx(
        (noise_estimate(a) + noise_estimate(b + np.float32([0, 0, 1]))) / 2
    )
    assert view_noise_estimate(points, views) > 0.2


def test_view_noise_estimate_falls_back_to_the_whole_cloud_without_views():
    points, _ = _thin_wall()
    whole = noise_estimate(points)
    assert view_noise_estimate(points, None) == whole
    assert view_noise_estimate(points, np.zeros(len(points), np.int32)) == whole
    with pytest.raises(InvalidInput) as info:
        view_noise_estimate(points, np.zeros(3, np.int32))
    assert info.value.code == "invalid_option"
