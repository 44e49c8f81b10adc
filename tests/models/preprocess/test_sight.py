from dataclasses import replace

import numpy as np
import pytest
import trimesh

from models.data.generate import part_of
from models.data.parts import make_part
from models.data.scanner import scan_mesh_detailed
from models.preprocess.sight import (
    BEHIND,
    FREE,
    NEAR,
    UNKNOWN,
    CarvedOccupancy,
    SightConfig,
    build_sight_lines,
    config_for,
    removed_volume,
    usable_poses,
)
from models.structures import PointCloud


def _box_scan(views=2, seed=0, preset="tripod-2-views"):
    box = trimesh.creation.box((200.0, 120.0, 80.0))
    box.apply_translation([0, 0, 40.0])  # standing on the floor
    result = scan_mesh_detailed(box, replace_views(preset, views), seed, units="mm")
    return box, result.cloud


def replace_views(preset, views):
    from models.data.scanner import with_views

    return with_views(preset, views)


def _lattice(mesh, n=40, pad=0.15):
    lo, hi = mesh.bounds
    grow = pad * (hi - lo)
    axes = [np.linspace(lo[i] - grow[i], hi[i] + grow[i], n) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)


def test_space_between_a_scanner_and_the_surface_it_hit_is_free():
    _box, cloud = _box_scan()
    sight = build_sight_lines(cloud)
    assert sight is not None and len(sight.views) == 2
    origin = cloud.scanner_positions[0].astype(np.float64)
    own = cloud.points[cloud.scan_index == 0].astype(np.float64)
    hits = own[np.random.default_rng(0).choice(len(own), 200, replace=False)]
    halfway = origin + 0.5 * (hits - origin)
    labels = sight.classify(halfway)
    assert (labels == FREE).mean() > 0.5  # the rest lie next to a bin without returns: not trusted
    assert (sight.classify(hits) == NEAR).mean() > 0.5


def test_the_inside_of_the_scanned_solid_is_never_free():
    box, cloud = _box_scan()
    sight = build_sight_lines(cloud)
    lattice = _lattice(box)
    inside = box.contains(lattice)
    assert inside.sum() > 1000
    labels = sight.classify(lattice)
    assert not (labels[inside] == FREE).any()
    assert (labels[~inside] == FREE).mean() > 0.1  # and it does say something outside


@pytest.mark.parametrize("part", [3, 7, 11])
@pytest.mark.parametrize("preset", ["single-view", "tripod-2-views", "noisy"])
def test_sight_lines_carve_at_most_a_thousandth_of_a_test_part(part, preset):
    family, seed = part_of("test", part)
    mesh = make_part(family, seed)
    cloud = scan_mesh_detailed(mesh, preset, seed, units="mm").cloud
    assert cloud.no_return_directions is not None  # the opt-in mode takes the sweep's no-returns
    sight = build_sight_lines(cloud, config_for("misses"))
    lattice = _lattice(mesh, n=48)
    inside = mesh.contains(lattice)
    carved = (sight.classify(lattice)[inside] == FREE).mean()
    assert carved <= 0.001, f"{family} {preset}: {carved:.4%} of the solid carved"


def test_a_dropout_among_returns_stays_unknown_not_free():
    # a patch of the wall that returned nothing (a dark sticker): the space behind it is not carved
    box, cloud = _box_scan(views=1)
    origin = cloud.scanner_positions[0]
    d = cloud.points - origin
    az = np.arctan2(d[:, 1], d[:, 0])
    el = np.arcsin(d[:, 2] / np.linalg.norm(d, axis=1))
    centre_az, centre_el = np.median(az), np.median(el)
    hole = (np.abs(az - centre_az) < 0.01) & (np.abs(el - centre_el) < 0.01)
    assert hole.sum() > 20
    # the sticker's directions are no-returns, as a gridded scan records them
    missed = d[hole] / np.linalg.norm(d[hole], axis=1, keepdims=True)
    holed = replace(
        cloud.select(~hole),
        no_return_directions=np.concatenate([cloud.no_return_directions, missed]).astype(np.float32),
        no_return_scan_index=np.concatenate([cloud.no_return_scan_index, np.zeros(len(missed), np.int32)]),
    )
    sight = build_sight_lines(holed, config_for("misses"))
    # points just behind the missing patch, inside the box
    behind = cloud.points[hole] + 5.0 * (cloud.points[hole] - origin) / np.linalg.norm(
        cloud.points[hole] - origin, axis=1, keepdims=True
    )
    assert box.contains(behind).all()
    assert not (sight.classify(behind) == FREE).any()


def test_directions_that_returned_nothing_beside_the_part_are_free_along_the_ray_when_asked():
    box, cloud = _box_scan(views=1)
    sight = build_sight_lines(cloud, SightConfig(empty_rays=True))
    no_rays = build_sight_lines(cloud)
    lattice = _lattice(box)
    outside = ~box.contains(lattice)
    assert (sight.classify(lattice)[outside] == FREE).mean() > (
        no_rays.classify(lattice)[outside] == FREE
    ).mean()


def test_poses_that_cannot_be_viewpoints_are_ignored():
    _box, cloud = _box_scan()
    assert usable_poses(cloud) == (True, "scanner poses")
    centre = cloud.points.mean(axis=0, keepdims=True)
    cases = {
        "no scanner poses": replace(cloud, scanner_positions=None, scan_index=None),
        "inside": replace(cloud, scanner_positions=np.concatenate([centre, cloud.scanner_positions[1:]])),
        "one position": replace(cloud, scanner_positions=np.zeros((2, 3), np.float32) + 5000.0),
        "scan index": replace(cloud, scan_index=None),
    }
    for expected, case in cases.items():
        ok, reason = usable_poses(case)
        assert not ok and expected in reason, (expected, reason)
        assert build_sight_lines(case) is None


def test_a_single_depth_camera_at_its_own_origin_is_a_viewpoint():
    _box, cloud = _box_scan(views=1)
    origin = cloud.scanner_positions[0]
    camera_frame = PointCloud(
        points=(cloud.points - origin).astype(np.float32),
        scanner_positions=np.zeros((1, 3), np.float32),
        units="mm",
    )
    assert usable_poses(camera_frame)[0]
    assert build_sight_lines(camera_frame) is not None


def test_carved_occupancy_skips_the_field_where_free_and_counts_what_it_removed():
    _box, cloud = _box_scan()
    sight = build_sight_lines(cloud)
    origin = cloud.scanner_positions[0].astype(np.float64)
    hit = cloud.points[cloud.scan_index == 0].astype(np.float64)
    halfway = (origin + 0.5 * (hit - origin)).astype(np.float32)
    free_points = halfway[sight.free(halfway)][:50]
    assert len(free_points) == 50
    asked = []

    def everywhere_inside(q):
        asked.append(len(q))
        return np.ones(len(q), np.float32)

    carved = CarvedOccupancy(everywhere_inside, sight)
    assert (carved(free_points) == 0).all()
    assert sum(asked) == 0  # the field was not asked about free space
    counting = CarvedOccupancy(everywhere_inside, sight, evaluate_free=True)
    counting(free_points)
    assert counting.report()["carved_inside_queries"] == 50


def test_removed_volume_is_zero_for_a_field_that_stays_inside_the_observed_solid():
    box, cloud = _box_scan()
    # in a unit frame: the box's own inside test as the field
    centre = box.bounds.mean(axis=0)
    scale = 1.0 / float(np.linalg.norm(box.extents) / 2 * 1.5)
    unit = replace(
        cloud,
        points=((cloud.points - centre) * scale).astype(np.float32),
        scanner_positions=((cloud.scanner_positions - centre) * scale).astype(np.float32),
    )
    sight = build_sight_lines(unit)

    def box_field(q):
        return box.contains(np.asarray(q, np.float64) / scale + centre).astype(np.float32)

    report = removed_volume(box_field, sight)
    assert report["removed_share"] == 0.0 and report["free_share"] > 0.05

    def blob_field(q):  # the box plus a bulge towards the first scanner
        towards = unit.scanner_positions[0] / np.linalg.norm(unit.scanner_positions[0])
        return np.maximum(box_field(q), (np.linalg.norm(q - 0.6 * towards, axis=1) < 0.2).astype(np.float32))

    assert removed_volume(blob_field, sight)["removed_volume"] > 0.005


def test_labels_are_the_four_channels():
    assert {UNKNOWN, NEAR, FREE, BEHIND} == {0, 1, 2, 3}


def test_space_behind_the_seen_surface_is_behind_and_beside_the_part_unknown():
    box, cloud = _box_scan(views=1)
    sight = build_sight_lines(cloud)
    lattice = _lattice(box, n=30, pad=0.0)
    # the core of the box, away from its silhouette: behind the seen faces, never free
    core = (np.abs(lattice - box.centroid) < 0.3 * box.extents).all(axis=1)
    labels = sight.classify(lattice[core])
    assert (labels == BEHIND).mean() > 0.8 and not (labels == FREE).any()
    # a point far off to the side of the window the scanner looked into has no return to be behind
    origin = cloud.scanner_positions[0].astype(np.float64)
    away = origin - 10.0 * (box.centroid - origin)
    assert sight.classify(away[None])[0] == UNKNOWN
