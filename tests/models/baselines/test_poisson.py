import numpy as np
import pytest

from models.baselines.poisson import PoissonConfig, depth_for_resolution, reconstruct_poisson
from models.methods import GridOptions, no_progress
from models.metrics import compare_meshes, mesh_quality
from models.registry import METHODS
from models.structures import PointCloud
from tests.models.baselines.conftest import as_mesh


def test_poisson_depth_for_resolution_is_log2_and_clamped():
    assert depth_for_resolution(128) == 7
    assert depth_for_resolution(256) == 8
    assert depth_for_resolution(8) == PoissonConfig().min_depth
    assert depth_for_resolution(1 << 20) == PoissonConfig().max_depth
    with pytest.raises(ValueError):
        depth_for_resolution(1)


def test_poisson_sphere_is_watertight_and_close_to_the_true_sphere(sphere, sphere_cloud):
    mesh = reconstruct_poisson(sphere_cloud, GridOptions(resolution=128), no_progress)
    quality = mesh_quality(mesh)
    assert quality["watertight"] and quality["components"] == 1 and quality["genus"] == 0
    assert quality["volume"] == pytest.approx(4 / 3 * np.pi, rel=0.01)
    radial = np.abs(np.linalg.norm(mesh.vertices, axis=1) - 1.0)
    assert radial.mean() < 2e-3 and radial.max() < 0.02
    ref = compare_meshes(mesh, as_mesh(sphere), n_samples=20_000, iou_points=20_000)
    # unit-cube convention: 20k samples per surface put the CD-L1 floor near 0.006
    assert ref["chamfer_l1"] < 0.008
    assert ref["fscore@0.01"] > 0.8 and ref["iou"] > 0.98


def test_poisson_box_is_watertight_with_the_right_volume(box_cloud):
    mesh = METHODS["poisson"].run(box_cloud, GridOptions(resolution=128), no_progress).mesh
    quality = mesh_quality(mesh)
    assert quality["watertight"]
    # Poisson rounds the box's edges, so its volume is a little under 1.2 * 0.8 * 0.5
    assert quality["volume"] == pytest.approx(0.48, rel=0.03)


def test_poisson_partial_scan_trims_the_invented_side_and_reports_it_open(sphere, sphere_cloud):
    keep = sphere_cloud.points[:, 2] > -0.3
    partial = sphere_cloud.select(keep)
    mesh = reconstruct_poisson(partial, GridOptions(resolution=128), no_progress)
    untrimmed = reconstruct_poisson(
        partial, GridOptions(resolution=128), no_progress, PoissonConfig(trim_below_median=np.inf)
    )
    # without trimming Poisson closes far below the data; trimming stops near the scan's edge
    assert untrimmed.vertices[:, 2].min() < -0.6
    assert mesh.vertices[:, 2].min() > -0.45
    assert not mesh_quality(mesh)["watertight"]


def test_poisson_estimates_outward_normals_when_the_scan_has_none(sphere_cloud):
    bare = PointCloud(points=sphere_cloud.points)
    mesh = reconstruct_poisson(bare, GridOptions(resolution=64), no_progress)
    quality = mesh_quality(mesh)
    assert quality["watertight"]
    assert quality["volume"] == pytest.approx(4 / 3 * np.pi, rel=0.03)  # positive: wound outward


def test_poisson_keeps_density_per_vertex_and_reports_progress(sphere_cloud):
    seen = []
    mesh = reconstruct_poisson(sphere_cloud, GridOptions(resolution=32), lambda s, f: seen.append(f))
    density = mesh.vertex_attributes["density"]
    assert density.shape == (len(mesh.vertices),) and np.isfinite(density).all()
    assert seen[-1] == 1.0 and seen == sorted(seen)
