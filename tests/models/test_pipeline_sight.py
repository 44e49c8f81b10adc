"""The pipeline's lines-of-sight stage: used where poses exist, reported, and it helps."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

from models.data.scanner import ScannerConfig, scan_mesh_detailed
from models.io import read_mesh
from models.pipeline import ReconstructOptions
from models.reconstruct import reconstruct
from models.structures import Mesh

SAMPLES = Path(__file__).resolve().parents[2] / "samples"
#: a tripod scanner on a 0.15 m part: 1 mm ranging noise, 1 % outliers, two stations
TRIPOD_1MM = ScannerConfig(
    views=2, sigma_m=0.001, sigma_per_m=0.0, elevation_deg=(15.0, 35.0), outlier_share=0.01
)


@pytest.fixture(scope="module")
def tless_scan():
    cad = read_mesh(SAMPLES / "obj_06.stl")
    tm = trimesh.Trimesh(cad.vertices, cad.faces)
    lo, hi = tm.bounds
    tm.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    tm.apply_scale(0.15 / float(np.max(hi - lo)))
    cloud = scan_mesh_detailed(tm, TRIPOD_1MM, 7, units="m").cloud
    return cloud, Mesh.from_trimesh(tm, units="m")


def _run(cloud, reference, method="implicit-hoppe", **kw):
    return reconstruct(
        cloud, ReconstructOptions(method=method, reference=reference, metric_points=30_000, **kw)
    ).metrics


@pytest.mark.slow
def test_lines_of_sight_keep_implicit_hoppe_out_of_space_the_scanners_saw_empty(tless_scan):
    from models.preprocess.sight import build_sight_lines

    cloud, reference = tless_scan
    sight = build_sight_lines(cloud)
    results = {
        mode: reconstruct(
            cloud,
            ReconstructOptions(
                method="implicit-hoppe", reference=reference, sight_lines=mode, metric_points=30_000
            ),
        )
        for mode in ("auto", "off")
    }

    def free_share(result):
        return sight.free(result.mesh.vertices[result.mesh.faces].mean(axis=1)).mean()

    on, off = results["auto"].metrics, results["off"].metrics
    assert on["sight_lines"]["used"] and on["sight_lines"]["applied"]
    assert on["sight_lines"]["removed_volume"] > 0 and on["sight_lines"]["volume_units"] == "m^3"
    assert not off["sight_lines"]["used"]
    assert free_share(results["auto"]) < 0.5 * free_share(results["off"])
    assert on["reference"]["chamfer_l1"] <= off["reference"]["chamfer_l1"]
    assert on["mesh"]["watertight"]


def test_a_scan_without_poses_says_why_lines_of_sight_were_not_used(tless_scan):
    cloud, _reference = tless_scan
    bare = replace(cloud, scanner_positions=None, scan_index=None)
    report = _run(bare, None, method="poisson-hull")["sight_lines"]
    assert report["used"] is False and report["reason"] == "no scanner poses"


def test_poisson_hull_leaves_no_face_in_space_a_scanner_saw_empty(tless_scan):
    from models.preprocess.sight import build_sight_lines

    cloud, _reference = tless_scan
    result = reconstruct(cloud, ReconstructOptions(method="poisson-hull", metric_points=30_000))
    assert result.metrics["sight_lines"]["applied"]
    assert 0 <= result.metrics["sight_lines"]["removed_face_share"] < 0.2
    sight = build_sight_lines(cloud)
    centroids = result.mesh.vertices[result.mesh.faces].mean(axis=1)
    assert sight.free(centroids).mean() < 0.01


def test_a_method_that_does_not_take_lines_of_sight_says_so(tless_scan):
    cloud, _ = tless_scan
    report = _run(cloud, None, method="poisson")["sight_lines"]
    assert report == {"used": False, "reason": "poisson does not take lines of sight"}


def test_misses_mode_takes_the_sweeps_no_returns_and_reports_them(tless_scan):
    cloud, _ = tless_scan
    auto = _run(cloud, None, sight_lines="auto")["sight_lines"]
    misses = _run(cloud, None, sight_lines="misses")["sight_lines"]
    assert auto["used"] and auto["empty_ray_bins"] == 0 and auto["no_return_bins"] == 0
    assert misses["used"] and misses["empty_ray_bins"] > 0 and misses["no_return_bins"] > 0
    assert misses["removed_volume"] >= auto["removed_volume"]


def test_sight_lines_option_is_validated():
    from models.errors import InvalidInput

    with pytest.raises(InvalidInput, match="sight_lines"):
        ReconstructOptions(sight_lines="sometimes")


@pytest.mark.slow
def test_tiled_reconstruction_takes_lines_of_sight_too(tless_scan):
    from models.preprocess.sight import build_sight_lines
    from models.scene.tiling import TilingConfig

    cloud, reference = tless_scan
    sight = build_sight_lines(cloud)
    tiled = TilingConfig(mode="on", tile_cells=32, detail=0.003)
    results = {
        mode: reconstruct(
            cloud,
            ReconstructOptions(
                method="implicit-hoppe",
                reference=reference,
                sight_lines=mode,
                tiling=tiled,
                metric_points=30_000,
            ),
        )
        for mode in ("auto", "off")
    }
    on, off = results["auto"].metrics, results["off"].metrics
    assert on["tiling"]["tiled"] and off["tiling"]["tiled"]
    assert on["sight_lines"]["applied"] and on["sight_lines"]["free_queries"] > 0
    assert (
        on["tiling"]["free_queries"] == on["sight_lines"]["free_queries"]
        and off["tiling"]["free_queries"] == 0
    )

    def free_share(result):
        return sight.free(result.mesh.vertices[result.mesh.faces].mean(axis=1)).mean()

    print("faces in free space, tiled on/off:", free_share(results["auto"]), free_share(results["off"]))
    assert free_share(results["off"]) > 0.005 and free_share(results["auto"]) < 0.5 * free_share(
        results["off"]
    )
    assert on["reference"]["chamfer_l1"] <= off["reference"]["chamfer_l1"] * 1.02
