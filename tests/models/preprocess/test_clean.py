import numpy as np
import pytest

from models.errors import InvalidInput
from models.preprocess import CleanConfig, clean
from models.structures import PointCloud


def _sphere(n, seed=0):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return (v / np.linalg.norm(v, axis=1, keepdims=True)).astype(np.float32)


def test_clean_counts_each_removal_step():
    p = _sphere(2000)
    far = np.array([[8.0, 8.0, 8.0], [-9.0, 7.0, 0.0]], dtype=np.float32)
    dup = p[:30].copy()
    near = p[30:40] + 1e-8
    bad = np.array([[np.nan, 0, 0], [0, np.inf, 0]], dtype=np.float32)
    cloud = PointCloud(np.concatenate([p, far, dup, near, bad]).astype(np.float32))
    out, report = clean(cloud, CleanConfig(outlier_std_ratio=5.0))
    assert report.input_points == 2044
    assert report.non_finite == 2
    assert report.duplicates == 40
    assert report.outliers == 2
    assert report.output_points == len(out) == 2000
    assert np.abs(out.points).max() <= 1.0 + 1e-6
    assert report.to_dict()["outliers"] == 2


def test_clean_exact_duplicates_only_with_zero_tolerance():
    p = _sphere(500)
    cloud = PointCloud(np.concatenate([p, p[:5], p[5:10] + 1e-5]))
    _, report = clean(cloud, CleanConfig(duplicate_tolerance=0.0, outlier_std_ratio=None))
    assert report.duplicates == 5
    _, report = clean(cloud, CleanConfig(duplicate_tolerance=1e-4, outlier_std_ratio=None))
    assert report.duplicates == 10


def test_clean_crop_box_keeps_inside_and_carries_attributes():
    p = _sphere(1000)
    colors = np.zeros((1000, 3), dtype=np.uint8)
    colors[:, 0] = np.arange(1000) % 256
    cloud = PointCloud(p, colors=colors)
    cfg = CleanConfig(crop_min=(0.0, -2.0, -2.0), crop_max=(2.0, 2.0, 2.0), outlier_std_ratio=None)
    out, report = clean(cloud, cfg)
    assert (out.points[:, 0] >= 0).all()
    assert report.cropped == int((p[:, 0] < 0).sum())
    kept = p[:, 0] >= 0
    np.testing.assert_array_equal(out.colors, colors[kept])


@pytest.mark.parametrize(
    "cfg",
    [CleanConfig(crop_min=(0, 0, 0)), CleanConfig(crop_min=(1, 0, 0), crop_max=(0, 1, 1))],
)
def test_clean_bad_crop_box_is_invalid_option(cfg):
    with pytest.raises(InvalidInput) as info:
        clean(PointCloud(_sphere(10)), cfg)
    assert info.value.code == "invalid_option"
