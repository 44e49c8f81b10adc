"""Which way is up: option, floor under genuine scanners, format, depth-camera frame, default."""

from dataclasses import replace

import numpy as np
import pytest

from models.data.parts import make_part
from models.data.scanner import SCANNER_PRESETS, scan_mesh_detailed
from models.io import read_cloud
from models.preprocess.up import depth_camera_frame, floor_under_scanners, infer_up
from models.structures import PointCloud

#: scan frame (Z-up) -> a Y-up frame: (x, y, z) -> (x, z, -y)
Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@pytest.fixture(scope="module")
def tripod_scan() -> PointCloud:
    """A part on a floor (z = 0) seen from two tripods, in millimetres, Z-up."""
    part = make_part("bearing_block", 0)
    part.apply_translation([0.0, 0.0, -part.bounds[0, 2]])
    config = replace(SCANNER_PRESETS["tripod-2-views"], floor=True, floor_size=0.8, max_rays=30_000)
    tripods = np.array([[0.0, -1400.0, 900.0], [200.0, 1400.0, 900.0]])
    return scan_mesh_detailed(part, config, seed=0, units="mm", scanner_positions=tripods).cloud


def _rotated(cloud: PointCloud, rotation: np.ndarray, source_format: str = "ply") -> PointCloud:
    return replace(
        cloud,
        points=(cloud.points.astype(np.float64) @ rotation.T).astype(np.float32),
        scanner_positions=(cloud.scanner_positions.astype(np.float64) @ rotation.T).astype(np.float32),
        source_format=source_format,
    )


def test_floor_under_the_scanners_gives_up_in_any_frame(tripod_scan):
    assert infer_up(replace(tripod_scan, source_format="ply")).up == (0.0, 0.0, 1.0)
    y_up = infer_up(_rotated(tripod_scan, Z_TO_Y))
    assert (y_up.up, y_up.source) == ((0.0, 1.0, 0.0), "floor")
    upside_down = infer_up(_rotated(tripod_scan, np.diag([1.0, -1.0, -1.0])))
    assert (upside_down.up, upside_down.source) == ((0.0, 0.0, -1.0), "floor")


def test_floor_is_not_used_without_poses_or_with_a_placeholder_pose(tripod_scan):
    no_poses = replace(_rotated(tripod_scan, Z_TO_Y), scanner_positions=None, scan_index=None)
    assert floor_under_scanners(no_poses) is None
    assert infer_up(no_poses).source == "default"
    centre = tripod_scan.points.mean(axis=0, keepdims=True)
    placeholder = replace(tripod_scan, scanner_positions=centre, scan_index=None, source_format="ply")
    assert floor_under_scanners(placeholder) is None


def test_option_beats_every_other_evidence(tripod_scan):
    chosen = infer_up(tripod_scan, override="-x")
    assert (chosen.up, chosen.source) == ((-1.0, 0.0, 0.0), "option")
    assert infer_up(tripod_scan, override=(0, 0, 3)).up == (0.0, 0.0, 1.0)


def test_a_floor_that_scene_clean_up_found_is_snapped_only_when_nearly_level(tripod_scan):
    bare = replace(tripod_scan, scanner_positions=None, scan_index=None, source_format="e57")
    tilted = infer_up(bare, floor_normal=(0.02, 0.99, 0.05))
    assert (tilted.up, tilted.source) == ((0.0, 1.0, 0.0), "floor")
    camera_table = infer_up(bare, floor_normal=(0.0, -0.8, -0.6))  # a table seen from a tilted camera
    assert camera_table.source == "floor" and np.allclose(camera_table.up, (0.0, -0.8, -0.6))


def test_formats_that_define_a_frame(samples_dir):
    las = infer_up(read_cloud(samples_dir / "simple.las"))
    assert (las.up, las.source) == ((0.0, 0.0, 1.0), "format")
    assert infer_up(read_cloud(samples_dir / "1.2-with-color.ptx")).source == "format"


def test_kinect_pcd_is_read_as_a_y_down_camera_frame(samples_dir):
    milk = read_cloud(samples_dir / "milk.pcd")
    assert depth_camera_frame(milk)
    up = infer_up(milk)
    assert (up.up, up.source) == ((0.0, -1.0, 0.0), "camera")


def test_cad_sampled_pcd_around_its_origin_is_no_camera_frame(samples_dir):
    part = read_cloud(samples_dir / "4096_obj_06.pcd")
    assert not depth_camera_frame(part)
    assert infer_up(part).source == "default"


def test_a_face_seen_head_on_in_one_view_is_no_floor():
    import trimesh

    column = trimesh.creation.box((0.2, 0.08, 0.3))
    camera = np.array([[0.0, -0.8, 0.0]])
    config = replace(SCANNER_PRESETS["tripod-2-views"], floor=False, max_rays=20_000, min_rays=10_000)
    cloud = scan_mesh_detailed(column, config, seed=0, units="m", scanner_positions=camera).cloud
    # nearly every return lies on the front face, with the camera in front of it
    assert floor_under_scanners(replace(cloud, source_format="ply")) is None
