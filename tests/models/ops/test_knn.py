import numpy as np
import pytest

from models.ops.knn import KnnIndex, knn, knn_brute_force


def test_knn_matches_brute_force_distances_and_indices():
    rng = np.random.default_rng(0)
    support = rng.normal(size=(500, 3)).astype(np.float32)
    query = rng.normal(size=(200, 3)).astype(np.float32)
    got = knn(query, support, k=8)
    ref = knn_brute_force(query, support, k=8)
    assert got.dists.shape == (200, 8) and got.dists.dtype == np.float32
    assert got.idx.dtype == np.int64
    np.testing.assert_allclose(got.dists, ref.dists, rtol=1e-5, atol=1e-6)
    # indices may differ only on exact distance ties; random normals have none
    np.testing.assert_array_equal(got.idx, ref.idx)


def test_knn_chunked_equals_unchunked():
    rng = np.random.default_rng(1)
    support = rng.uniform(size=(300, 3))
    query = rng.uniform(size=(1001, 3))
    a = knn(query, support, k=5, chunk=97)
    b = knn(query, support, k=5)
    np.testing.assert_array_equal(a.idx, b.idx)
    np.testing.assert_array_equal(a.dists, b.dists)


def test_knn_k1_returns_two_dimensional_arrays():
    support = np.eye(3, dtype=np.float32)
    res = knn(np.array([[0.9, 0.1, 0.0]]), support, k=1)
    assert res.idx.shape == (1, 1) and res.idx[0, 0] == 0
    assert res.dists[0, 0] == pytest.approx(np.sqrt(0.02), rel=1e-5)


def test_knn_index_rejects_bad_shapes_and_k():
    with pytest.raises(ValueError):
        KnnIndex(np.zeros((4, 2)))
    index = KnnIndex(np.zeros((4, 3)))
    with pytest.raises(ValueError):
        index.query(np.zeros((1, 3)), k=5)
    with pytest.raises(ValueError):
        index.query(np.zeros((1, 3)), k=0)
