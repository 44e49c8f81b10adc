import numpy as np
import pytest

from models.errors import InvalidInput
from models.preprocess.planes import ransac_plane
from models.scene.cleanup import SceneCleanConfig, clean_scene, radius_outliers
from models.structures import PointCloud


def _floor_and_box(tilt_deg: float = 0.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A 2 x 2 m floor (20k points, 2 mm noise) tilted about x, and a 0.3 m cube's faces above it."""
    rng = np.random.default_rng(seed)
    floor = np.c_[rng.uniform(-1, 1, (20000, 2)), rng.normal(0, 0.002, 20000)]
    u = rng.uniform(-0.15, 0.15, (6000, 2))
    faces = [np.c_[u[:1000, 0], u[:1000, 1], np.full(1000, 0.35)]]
    for axis in (0, 1):
        for side in (-0.15, 0.15):
            f = np.c_[u[:1000, 0], u[:1000, 1] + 0.2][:, :2]
            pts = np.zeros((1000, 3))
            pts[:, axis] = side
            pts[:, 1 - axis] = f[:, 0]
            pts[:, 2] = f[:, 1] + 0.0
            faces.append(pts)
    box = np.concatenate(faces)
    t = np.radians(tilt_deg)
    rot = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    return floor @ rot.T, box @ rot.T


def test_ransac_plane_finds_the_dominant_plane():
    floor, box = _floor_and_box()
    pts = np.concatenate([floor, box])
    n, d, inliers = ransac_plane(pts, 0.01, 200, np.random.default_rng(0))
    assert abs(abs(n[2]) - 1) < 1e-3 and abs(d) < 0.005
    assert inliers[: len(floor)].mean() > 0.99 and inliers[len(floor) :].mean() < 0.2


@pytest.mark.parametrize("tilt", [0.0, 35.0])
def test_clean_scene_removes_a_tilted_floor_and_keeps_the_object(tilt):
    floor, box = _floor_and_box(tilt)
    cloud = PointCloud(points=np.concatenate([floor, box]).astype(np.float32))
    out, report = clean_scene(cloud, SceneCleanConfig(remove_floor=True, plane_threshold=0.01))
    assert report.planes[0].kind == "floor"
    assert report.planes[0].removed >= len(floor)
    # at most the box's bottom centimetre goes with the floor
    assert len(out) >= 0.97 * len(box)


def test_clean_scene_with_up_ignores_a_bigger_wall():
    rng = np.random.default_rng(1)
    wall = np.c_[rng.uniform(-2, 2, 30000), np.full(30000, 1.0), rng.uniform(0, 3, 30000)]
    floor = np.c_[rng.uniform(-2, 2, (10000, 2)), np.zeros(10000)]
    cloud = PointCloud(points=np.concatenate([wall, floor]).astype(np.float32))
    _, report = clean_scene(cloud, SceneCleanConfig(remove_floor=True, up=(0, 0, 1), plane_threshold=0.01))
    assert abs(report.planes[0].normal[2]) > 0.99
    _, dominant = clean_scene(cloud, SceneCleanConfig(remove_floor=True, plane_threshold=0.01))
    assert abs(dominant.planes[0].normal[1]) > 0.99  # without up the wall is the dominant plane


def test_clean_scene_walls_are_removed_beside_the_floor():
    rng = np.random.default_rng(2)
    floor = np.c_[rng.uniform(-2, 2, (20000, 2)), np.zeros(20000)]
    wall = np.c_[rng.uniform(-2, 2, 10000), np.full(10000, 2.0), rng.uniform(0, 2, 10000)]
    blob = rng.normal(0, 0.1, (3000, 3)) + [0, 0, 0.5]
    cloud = PointCloud(points=np.concatenate([floor, wall, blob]).astype(np.float32))
    out, report = clean_scene(
        cloud, SceneCleanConfig(remove_floor=True, remove_walls=True, up=(0, 0, 1), plane_threshold=0.02)
    )
    assert [p.kind for p in report.planes] == ["floor", "wall"]
    assert abs(report.planes[1].normal[1]) > 0.99
    assert 0.9 * len(blob) <= len(out) <= len(blob)


def test_clean_scene_floor_up_side_follows_the_scanner():
    floor, box = _floor_and_box()
    # the same scene seen from below a glass floor: the kept side is the scanner's side
    pts = np.concatenate([floor, -box])
    cloud = PointCloud(
        points=pts.astype(np.float32), scanner_positions=np.array([[0, 0, -2.0]], dtype=np.float32)
    )
    out, report = clean_scene(cloud, SceneCleanConfig(remove_floor=True, plane_threshold=0.01))
    assert report.planes[0].normal[2] < -0.99
    assert (out.points[:, 2] < 0).mean() > 0.99


def test_radius_outliers_flags_isolated_points():
    rng = np.random.default_rng(3)
    dense = rng.uniform(0, 1, (5000, 3))
    lonely = np.array([[5.0, 5, 5], [-5, 0, 0]])
    bad = radius_outliers(np.concatenate([dense, lonely]), 0.2, 4)
    assert bad[-2:].all() and bad[:-2].mean() < 0.01


def test_max_range_drops_points_far_from_their_scanner():
    pts = np.array([[1.0, 0, 0], [3.0, 0, 0], [10.0, 0, 0], [10.5, 0, 0]], dtype=np.float32)
    cloud = PointCloud(
        points=pts,
        scanner_positions=np.array([[0, 0, 0], [10, 0, 0]], dtype=np.float32),
        scan_index=np.array([0, 0, 0, 1], dtype=np.int32),
    )
    out, report = clean_scene(cloud, SceneCleanConfig(max_range=2.0))
    assert report.far == 2 and out.points[:, 0].tolist() == [1.0, 10.5]


def test_scene_clean_config_walls_need_floor():
    with pytest.raises(InvalidInput) as err:
        SceneCleanConfig(remove_walls=True)
    assert err.value.code == "invalid_option"
