import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import trimesh

from models.baselines.implicit import hoppe_provider, reconstruct_hoppe
from models.data.sampling import surface_samples
from models.errors import InvalidInput
from models.meshing import is_watertight
from models.methods import GridOptions
from models.metrics import compare_meshes
from models.pipeline import ReconstructOptions
from models.preprocess import normalize_unit_sphere
from models.reconstruct import reconstruct
from models.scene.tiling import TilingConfig, _Tiles, plan_tiles, tiled_mesh
from models.structures import PointCloud


def _rod(length: float, n_per_mm: float = 100.0, seed: int = 0) -> PointCloud:
    """A closed cylinder r = 20 mm along x, sampled with true outward normals."""
    m = trimesh.creation.cylinder(radius=20, height=length, sections=48)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    p, n = surface_samples(m, int(n_per_mm * length), seed)
    return PointCloud(points=p.astype(np.float32), normals=n.astype(np.float32), units="mm")


def test_tiled_rod_matches_untiled_without_seams():
    unit, _ = normalize_unit_sphere(_rod(300.0, 200.0))
    whole = reconstruct_hoppe(unit, GridOptions(resolution=128))
    cfg = TilingConfig(mode="on", tile_cells=32)
    plan = plan_tiles(unit.points, 128, cfg)
    assert plan.tiled and plan.blocks[0] >= 3  # the rod spans several tiles along x
    tiled, report = tiled_mesh(unit, hoppe_provider, plan, cfg)
    assert report["blocks_meshed"] >= 3
    assert is_watertight(whole) and is_watertight(tiled)
    m = compare_meshes(tiled, whole, n_samples=20000, iou_points=20000)
    assert m["chamfer_l1"] < 0.005 and m["iou"] > 0.95


def test_blend_weights_are_a_partition_of_unity():
    cloud = _rod(300.0, 20.0)
    cfg = TilingConfig(mode="on", detail=2.0, tile_cells=16, min_tile_points=1)
    plan = plan_tiles(cloud.points, 64, cfg)
    tiles = _Tiles(cloud, hoppe_provider, plan, cfg)
    rng = np.random.default_rng(0)
    lo = np.asarray(plan.origin)
    hi = lo + np.asarray(plan.blocks) * plan.cell * cfg.tile_cells
    x = rng.uniform(lo, hi, (5000, 3))
    total = np.zeros(len(x))
    for a in range(plan.blocks[0]):
        for b in range(plan.blocks[1]):
            for c in range(plan.blocks[2]):
                total += tiles.weight((a, b, c), x)
    assert np.allclose(total, 1.0, atol=1e-9)


def test_plan_tiles_auto_tiles_only_when_the_detail_needs_it():
    pts = _rod(1000.0, 2.0).points
    coarse = plan_tiles(pts, 128, TilingConfig(detail=10.0))
    fine = plan_tiles(pts, 128, TilingConfig(detail=1.0))
    assert not coarse.tiled and fine.tiled
    assert fine.occupied_tiles <= fine.tiles and fine.max_queries > 0
    assert not plan_tiles(pts, 128, TilingConfig(mode="off", detail=1.0)).tiled


def test_pipeline_tiling_implicit_hoppe_and_refuses_poisson():
    cloud = _rod(200.0, 40.0)
    out = reconstruct(
        cloud,
        ReconstructOptions(
            method="implicit-hoppe", resolution=64, tiling=TilingConfig(detail=2.0, tile_cells=32)
        ),
    )
    assert out.metrics["tiling"]["tiled"] and out.metrics["mesh"]["watertight"]
    lo, hi = out.mesh.vertices.min(axis=0), out.mesh.vertices.max(axis=0)
    assert np.allclose(hi - lo, [200, 40, 40], atol=4.0)  # scan units and frame
    with pytest.raises(InvalidInput) as err:
        reconstruct(cloud, ReconstructOptions(method="poisson", tiling=TilingConfig(mode="on")))
    assert err.value.code == "invalid_option"
    plain = reconstruct(
        cloud, ReconstructOptions(method="poisson", resolution=64, tiling=TilingConfig(detail=0.5))
    )
    assert plain.metrics["tiling"]["tiled"] is False


_MEMORY_PROBE = textwrap.dedent(
    """
    import json, sys, tracemalloc
    sys.path.insert(0, {test_dir!r})
    import models.scene.tiling as T
    from models.baselines.implicit import hoppe_provider
    from test_tiling import _rod
    marks = {{}}
    merge = T.merge_vertices

    def measured_merge(*a, **k):
        # the tile loop ends here: its peak, and what it holds (the accumulated mesh pieces)
        marks["loop_peak"], marks["loop_end"] = tracemalloc.get_traced_memory()[::-1]
        return merge(*a, **k)

    T.merge_vertices = measured_merge
    cloud = _rod({length}, 60.0)
    cfg = T.TilingConfig(mode="on", detail=2.0, tile_cells=32)
    plan = T.plan_tiles(cloud.points, 64, cfg)
    tracemalloc.start()
    mesh, report = T.tiled_mesh(cloud, hoppe_provider, plan, cfg)
    peak = tracemalloc.get_traced_memory()[1]
    out = mesh.vertices.nbytes + mesh.faces.nbytes
    print(json.dumps({{"tiles": plan.tiles, "peak": peak, "output": out, **marks}}))
    """
)


def _probe(length: float) -> dict:
    from pathlib import Path

    code = _MEMORY_PROBE.format(test_dir=str(Path(__file__).parent), length=length)
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_tiled_memory_is_bounded_by_the_tile_as_the_part_grows():
    short, long = _probe(150.0), _probe(600.0)
    assert long["tiles"] >= 3 * short["tiles"]
    # the tile loop's working set (peak minus the mesh pieces it has accumulated) stays flat
    work_short = short["loop_peak"] - short["loop_end"]
    work_long = long["loop_peak"] - long["loop_end"]
    assert work_long < 1.5 * work_short
    # and the whole run costs a bounded multiple of its output, not of the part's volume
    assert long["peak"] < 30 * long["output"] + 8e6


def test_plan_extent_counts_every_tile_and_a_huge_plan_is_not_counted_tile_by_tile():
    from models.scene.tiling import plan_extent

    cfg = TilingConfig(detail=2.0, tile_cells=32)
    box = plan_extent(np.zeros(3), np.array([3000.0, 500.0, 500.0]), 128, cfg)
    assert box.tiled and box.occupied_tiles == box.tiles >= 47 * 8 * 8
    assert 0 < box.expected_queries < box.max_queries
    # 0.001 mm on a 1 m rod would be ~10^14 tiles: planned (and refusable) without a count per tile
    huge = plan_tiles(_rod(1000.0, 2.0).points, 128, TilingConfig(detail=0.001))
    assert huge.tiles > cfg.max_tiles and huge.occupied_tiles == huge.tiles


def test_plan_seconds_use_the_build_time_and_the_query_rate():
    pts = _rod(600.0, 5.0).points
    plan = plan_tiles(
        pts, 64, TilingConfig(detail=2.0, tile_cells=32), queries_per_second=1e4, build_seconds=2.0
    )
    assert plan.estimated_seconds == pytest.approx(plan.occupied_tiles * 2.0 + plan.expected_queries / 1e4)
    assert plan_tiles(pts, 64, TilingConfig(detail=2.0)).estimated_seconds is None
