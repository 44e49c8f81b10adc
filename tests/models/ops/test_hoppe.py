"""Hoppe's smoothed signed distance to oriented points (``models.ops.hoppe``)."""

import numpy as np

from models.ops.hoppe import hoppe_distance
from models.ops.knn import KnnIndex


def _sphere(n: int = 4000, seed: int = 0) -> np.ndarray:
    p = np.random.default_rng(seed).normal(size=(n, 3)).astype(np.float32)
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def test_hoppe_distance_is_negative_inside_positive_outside_and_near_the_true_distance():
    points = _sphere()
    index = KnnIndex(points)
    query = np.array([[0, 0, 0.9], [0, 0, 1.1], [0.5, 0.0, 0.0], [0, 1.05, 0]], dtype=np.float32)
    sdf, res = hoppe_distance(index, points, query, k=16, h2=0.05**2)
    assert sdf.dtype == np.float32 and res.idx.shape == (4, 16)
    assert sdf[0] < 0 < sdf[1] and sdf[2] < 0 < sdf[3]
    np.testing.assert_allclose(sdf[[0, 1, 3]], [-0.1, 0.1, 0.05], atol=0.01)


def test_flipped_normals_flip_the_sign():
    points = _sphere()
    index = KnnIndex(points)
    query = np.array([[0, 0, 1.2]], dtype=np.float32)
    outward, _ = hoppe_distance(index, points, query, 8, 0.01)
    inward, _ = hoppe_distance(index, -points, query, 8, 0.01)
    np.testing.assert_allclose(outward, -inward)
