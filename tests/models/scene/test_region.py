import numpy as np
import pytest

from models.errors import InvalidInput
from models.scene.region import Ball, Box, apply_region
from models.structures import PointCloud


def _grid_cloud(offset=(0.0, 0.0, 0.0)) -> PointCloud:
    g = np.stack(np.meshgrid(*[np.arange(10.0)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    return PointCloud(points=g.astype(np.float32), offset=np.asarray(offset, dtype=np.float64), units="ft")


def test_box_from_corners_keeps_exactly_the_points_inside():
    cloud = _grid_cloud()
    out, report = apply_region(cloud, crop=Box.from_corners((1.5, 1.5, 1.5), (4.5, 3.5, 9.5)))
    assert report["kept_points"] == 3 * 2 * 8 == len(out)
    assert out.points.min(axis=0).tolist() == [2, 2, 2] and out.points.max(axis=0).tolist() == [4, 3, 9]


def test_oriented_box_rotated_45_degrees_keeps_a_diamond():
    cloud = _grid_cloud()
    # a thin box along the diagonal x = y at z = 0: only points on (or next to) the diagonal
    box = Box.oriented((4.5, 4.5, 0.0), (7.0, 0.3, 0.2), yaw_deg=45.0)
    out, _ = apply_region(cloud, crop=box)
    assert len(out) == 10
    assert np.all(out.points[:, 0] == out.points[:, 1])


def test_ball_roi_uses_the_true_georeferenced_frame():
    cloud = _grid_cloud(offset=(636000.0, 849000.0, 400.0))
    out, _ = apply_region(cloud, roi=Ball((636005.0, 849005.0, 405.0), 1.01))
    assert len(out) == 7  # the centre and its six axis neighbours
    assert np.allclose(out.points.mean(axis=0), 5.0)


def test_crop_missing_the_scan_is_empty_region_with_the_bbox():
    cloud = _grid_cloud(offset=(1000.0, 0.0, 0.0))
    with pytest.raises(InvalidInput) as err:
        apply_region(cloud, crop=Box.from_corners((0, 0, 0), (9, 9, 9)))  # local numbers, wrong frame
    assert err.value.code == "empty_region"
    assert err.value.details["bbox_min"][0] == 1000.0


@pytest.mark.parametrize(
    "make",
    [
        lambda: Box.from_corners((0, 0, 0), (0, 1, 1)),
        lambda: Box((0, 0, 0), (1, -1, 1)),
        lambda: Box((0, 0, 0), (1, 1, 1), rotation=((2, 0, 0), (0, 1, 0), (0, 0, 1))),
        lambda: Ball((0, 0, 0), 0.0),
        lambda: Ball((0, 0, float("nan")), 1.0),
    ],
)
def test_region_bad_parameters_are_invalid_option(make):
    with pytest.raises(InvalidInput) as err:
        make()
    assert err.value.code == "invalid_option"
