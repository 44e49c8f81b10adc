import numpy as np

from models.ops.knn import knn
from models.preprocess import farthest_point_sample, voxel_downsample


def _max_gap(points, chosen):
    """Largest distance from any point to its nearest chosen sample (covering radius)."""
    return float(knn(points, points[chosen], 1).dists.max())


def test_farthest_point_sample_covers_better_than_random():
    rng = np.random.default_rng(0)
    p = rng.uniform(-1, 1, size=(20_000, 3)).astype(np.float32)
    fps = farthest_point_sample(p, 256, seed=0)
    rand = rng.choice(len(p), 256, replace=False)
    assert len(np.unique(fps)) == 256 and fps.dtype == np.int64
    assert _max_gap(p, fps) < 0.7 * _max_gap(p, rand)


def test_farthest_point_sample_deterministic_by_seed_and_clamped():
    p = np.random.default_rng(1).normal(size=(500, 3))
    a = farthest_point_sample(p, 50, seed=3)
    np.testing.assert_array_equal(a, farthest_point_sample(p, 50, seed=3))
    assert not np.array_equal(a, farthest_point_sample(p, 50, seed=4))
    assert sorted(farthest_point_sample(p, 800)) == list(range(500))


def test_farthest_point_sample_picks_extremes_first():
    # on a line, whatever the start, the first three picks contain both ends
    p = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [10, 0, 0]], dtype=np.float32)
    for seed in range(8):
        idx = farthest_point_sample(p, 3, seed=seed)
        assert {0, 3} <= set(idx.tolist()), (seed, idx)


def test_voxel_downsample_one_point_per_voxel_nearest_centroid():
    rng = np.random.default_rng(2)
    p = rng.uniform(0, 1, size=(5000, 3))
    idx = voxel_downsample(p, 0.25)
    keys = np.floor((p[idx] - p.min(axis=0)) / 0.25).astype(int)
    assert len({tuple(k) for k in keys}) == len(idx) == 64
    # in a single voxel the kept point is the one nearest the mean
    cluster = np.array([[0.0, 0, 0], [0.02, 0, 0], [0.01, 0.001, 0]])
    assert voxel_downsample(cluster, 1.0).tolist() == [2]
