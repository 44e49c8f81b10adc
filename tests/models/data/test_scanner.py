"""Virtual scanner: determinism, real occlusion, calibrated noise, dropout, outliers, units."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from models.data.parts import make_part
from models.data.scanner import SCANNER_PRESETS, ScannerConfig, scan_mesh, scan_mesh_detailed
from models.errors import InvalidInput, UnknownComponent
from models.structures import PointCloud

IDEAL = SCANNER_PRESETS["clean"]


def test_scan_mesh_returns_cloud_with_scanner_positions_and_index():
    mesh = make_part("flange", 3)
    cloud = scan_mesh(mesh, "tripod-2-views", seed=1)
    assert isinstance(cloud, PointCloud)
    assert cloud.units == "mm"
    assert cloud.points.dtype == np.float32
    assert cloud.scanner_positions.shape == (2, 3)
    assert set(np.unique(cloud.scan_index)) == {0, 1}


@pytest.mark.parametrize("preset", list(SCANNER_PRESETS))
def test_scan_mesh_same_seed_identical_different_seed_differs(preset):
    mesh = make_part("u_bracket", 11)
    a = scan_mesh(mesh, preset, seed=5)
    b = scan_mesh(mesh, preset, seed=5)
    c = scan_mesh(mesh, preset, seed=6)
    assert np.array_equal(a.points, b.points)
    assert np.array_equal(a.scan_index, b.scan_index)
    assert not np.array_equal(a.scanner_positions, c.scanner_positions)


def test_scan_mesh_never_sees_a_hidden_inner_face():
    # a closed box with a closed cavity inside: the cavity's faces exist but no ray can reach them
    outer = trimesh.creation.box(extents=(200.0, 160.0, 120.0))
    inner = trimesh.creation.box(extents=(100.0, 80.0, 60.0))
    inner.invert()
    solid = trimesh.util.concatenate([outer, inner])
    solid.apply_translation((0, 0, 60.0))
    n_outer = len(outer.faces)
    res = scan_mesh_detailed(solid, IDEAL, seed=0)
    assert len(res.cloud) > 5000
    assert (res.face_index < n_outer).all()
    p = res.cloud.points
    in_cavity = (np.abs(p[:, 0]) < 51) & (np.abs(p[:, 1]) < 41) & (np.abs(p[:, 2] - 60) < 31)
    assert not in_cavity.any()


def test_scan_mesh_every_point_is_visible_from_its_scanner_by_an_independent_ray_cast():
    # a self-occluding part; re-cast each point's ray with trimesh's pure-numpy intersector
    mesh = make_part("u_bracket", 2)
    res = scan_mesh_detailed(mesh, IDEAL, seed=3)
    rng = np.random.default_rng(0)
    pick = rng.choice(len(res.cloud), size=300, replace=False)
    origins = res.cloud.scanner_positions[res.cloud.scan_index[pick]].astype(np.float64)
    pts = res.cloud.points[pick].astype(np.float64)
    dirs = pts - origins
    dist = np.linalg.norm(dirs, axis=1)
    dirs /= dist[:, None]
    ref = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    loc, ray_idx, tri = ref.intersects_location(origins, dirs, multiple_hits=True)
    first = np.full(len(pick), np.inf)
    d_hit = np.linalg.norm(loc - origins[ray_idx], axis=1)
    np.minimum.at(first, ray_idx, d_hit)
    # the nearest surface along each ray is the scanned point itself (no face in front of it)
    assert np.allclose(first, dist, atol=1e-3)


def _plane_scan(cfg: ScannerConfig, origin=(-1200.0, 0.0, 1500.0), seed: int = 0):
    plane = trimesh.creation.box(extents=(1500.0, 1500.0, 10.0))
    plane.apply_translation((0, 0, 5.0))
    origin = np.array([origin])
    return plane, scan_mesh_detailed(plane, cfg, seed=seed, scanner_positions=origin)


def test_scan_mesh_measured_noise_matches_configured_sigma():
    cfg = replace(IDEAL, sigma_m=0.0015, sigma_per_m=0.002, min_rays=20_000, max_rays=20_000)
    _, res = _plane_scan(cfg)
    o = res.cloud.scanner_positions[0].astype(np.float64)
    p = res.cloud.points.astype(np.float64)
    d = p - o
    r = np.linalg.norm(d, axis=1)
    d /= r[:, None]
    t_true = (10.0 - o[2]) / d[:, 2]  # exact range to the plane z = 10 along each ray
    residual = r - t_true
    sigma = (cfg.sigma_m + cfg.sigma_per_m * t_true * 1e-3) * 1e3  # mm
    z = residual / sigma
    assert len(z) > 5000
    assert abs(z.mean()) < 0.05
    assert abs(z.std() - 1.0) < 0.1


def test_scan_mesh_clean_preset_points_lie_on_the_surface():
    _, res = _plane_scan(IDEAL)
    p = res.cloud.points.astype(np.float64)
    assert len(p) > 2000
    # box signed distance, zero on its surface (top and the side facing the scanner)
    sdf = np.max(np.abs(p - (0.0, 0.0, 5.0)) - (750.0, 750.0, 5.0), axis=1)
    assert np.abs(sdf).max() < 1e-3


def test_scan_mesh_from_straight_above_covers_the_part_below():
    _, res = _plane_scan(IDEAL, origin=(0.0, 0.0, 1500.0))
    p = res.cloud.points
    assert len(p) > 2000
    assert np.abs(p[:, :2]).min(axis=0).max() < 20  # points right below the scanner too


def test_scan_mesh_drops_grazing_returns():
    cfg = replace(IDEAL, grazing_start_deg=60.0, grazing_stop_deg=75.0)
    mesh = make_part("housing", 4)
    res = scan_mesh_detailed(mesh, cfg, seed=2)
    o = res.cloud.scanner_positions[res.cloud.scan_index].astype(np.float64)
    d = res.cloud.points - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    inc = np.degrees(np.arccos(np.clip(-np.einsum("ij,ij->i", d, res.true_normals), -1, 1)))
    assert inc.max() <= 75.0 + 0.5
    full = scan_mesh_detailed(mesh, IDEAL, seed=2)
    assert len(res.cloud) < len(full.cloud)


def test_scan_mesh_noisy_preset_has_configured_outlier_share_and_floor_on_the_floor():
    mesh = make_part("bearing_block", 1)
    res = scan_mesh_detailed(mesh, "noisy", seed=4)
    share = res.is_outlier.mean()
    assert share == pytest.approx(SCANNER_PRESETS["noisy"].outlier_share, rel=0.1)
    assert res.is_floor.sum() > 100
    floor_z = res.cloud.points[res.is_floor & ~res.is_outlier, 2]
    assert np.abs(floor_z).max() < 20.0  # within a few noise sigmas of z = 0


def test_scan_mesh_places_tripods_at_realistic_ranges_and_view_sizes():
    for family, seed in [("gear", 0), ("beam", 1), ("shaft", 2), ("pipe_run", 3)]:
        mesh = make_part(family, seed)
        cfg = SCANNER_PRESETS["tripod-4-views"]
        cloud = scan_mesh(mesh, cfg, seed=seed)
        centre = mesh.bounds.mean(axis=0)
        rng_m = np.linalg.norm(cloud.scanner_positions - centre, axis=1) / 1000
        assert (rng_m >= cfg.range_m[0] - 1e-6).all() and (rng_m <= cfg.range_m[1] + 1e-6).all()
        assert (cloud.scanner_positions[:, 2] > mesh.bounds[1, 2] * 0.5).all()  # above the part
        assert (cloud.scanner_positions[:, 2] / 1000 <= cfg.max_height_m + 1e-6).all()
        per_view = np.bincount(cloud.scan_index, minlength=4)
        assert (per_view >= 500).all() and (per_view <= 25_000).all(), (family, per_view)


def test_scan_mesh_units_metres_gives_the_same_scan_scaled():
    mesh_mm = make_part("tee", 6)
    mesh_m = mesh_mm.copy()
    mesh_m.apply_scale(1e-3)
    a = scan_mesh(mesh_mm, "tripod-2-views", seed=9, units="mm")
    b = scan_mesh(mesh_m, "tripod-2-views", seed=9, units="m")
    assert b.units == "m"
    assert abs(len(a) - len(b)) <= 0.01 * len(a)
    assert np.allclose(a.scanner_positions * 1e-3, b.scanner_positions, rtol=1e-5, atol=1e-6)


def test_scan_mesh_bad_preset_and_units_raise_typed_errors():
    mesh = make_part("pipe", 0)
    with pytest.raises(UnknownComponent):
        scan_mesh(mesh, "laser-from-space", seed=0)
    with pytest.raises(InvalidInput) as e:
        scan_mesh(mesh, "clean", seed=0, units="parsecs")
    assert e.value.code == "invalid_option"
