import numpy as np
import pytest

from models.errors import InvalidInput
from models.scene.cluster import ClusterConfig, segment_objects, voxel_labels
from models.structures import PointCloud


def _blobs(centres, n=2000, sigma=0.05, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(0, sigma, (n, 3)) + c for c in centres])


def test_voxel_labels_match_brute_force_connected_components():
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(4)
    pts = rng.uniform(0, 1, (600, 3))
    gap = 0.08
    labels = voxel_labels(pts, gap)
    # reference: voxels 26-connected == voxel keys within Chebyshev distance 1
    keys = np.floor((pts - pts.min(axis=0)) / gap)
    tree = cKDTree(keys)
    pairs = tree.query_pairs(1.0, p=np.inf, output_type="ndarray")
    from scipy.sparse import coo_matrix

    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(pts), len(pts)))
    _, ref = connected_components(g, directed=False)
    # same partition: a bijection between label sets
    assert len(set(zip(labels, ref, strict=True))) == len(set(labels)) == len(set(ref))


def test_segment_objects_separates_blobs_sorted_by_size_in_true_frame():
    pts = np.concatenate([_blobs([[0, 0, 0]], n=3000), _blobs([[2, 0, 0], [0, 2, 0]], n=1000, seed=1)])
    cloud = PointCloud(points=pts.astype(np.float32), offset=np.array([1000.0, 0, 0]))
    objects, index, report = segment_objects(cloud, ClusterConfig(gap=0.3))
    assert len(objects) == 3 and report["objects"] == 3
    assert [o.point_count for o in objects] == [3000, 1000, 1000]
    assert abs(objects[0].centroid[0] - 1000.0) < 0.05
    assert np.all(index[:3000] == 0)


def test_segment_objects_drops_debris_by_points_and_size():
    pts = np.concatenate(
        [
            _blobs([[0, 0, 0]], n=3000),
            _blobs([[3, 0, 0]], n=50, seed=2),
            _blobs([[0, 3, 0]], n=500, sigma=0.01, seed=3),
        ]
    )
    cloud = PointCloud(points=pts.astype(np.float32))
    objects, index, report = segment_objects(
        cloud, ClusterConfig(gap=0.3, min_object_points=100, min_object_size=0.2)
    )
    assert len(objects) == 1 and report["debris_points"] == 550
    assert (index[3000:] == -1).all()


def test_segment_objects_automatic_gap_splits_two_parts():
    pts = _blobs([[0, 0, 0], [1.0, 0, 0]], n=4000, sigma=0.08)
    objects, _, report = segment_objects(PointCloud(points=pts.astype(np.float32)))
    assert len(objects) == 2 and 0 < report["gap"] < 0.5


def test_segment_objects_min_voxel_points_ignores_a_sparse_bridge():
    bridge = np.c_[np.linspace(0.2, 1.8, 12), np.zeros(12), np.zeros(12)]
    pts = np.concatenate([_blobs([[0, 0, 0], [2, 0, 0]], n=3000), bridge])
    cloud = PointCloud(points=pts.astype(np.float32))
    merged, _, _ = segment_objects(cloud, ClusterConfig(gap=0.2))
    split, _, _ = segment_objects(cloud, ClusterConfig(gap=0.2, min_voxel_points=3))
    assert len(merged) == 1 and len(split) == 2


def test_cluster_config_rejects_bad_values():
    with pytest.raises(InvalidInput):
        ClusterConfig(gap=0.0)
