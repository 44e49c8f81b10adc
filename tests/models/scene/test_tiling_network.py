"""The occupancy network (``c2r3d-nocomplete``, shipped weights) as a tiling provider: a long
part reconstructed in tiles is watertight, one piece, close to the untiled network reconstruction,
and never holds more than three slabs of encoded tiles.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from models.data.sampling import surface_samples
from models.metrics import compare_meshes
from models.nets.occupancy_method import get_networks, iso_level, weights_ready
from models.pipeline import ReconstructOptions
from models.reconstruct import reconstruct
from models.scene import tiling as tiling_module
from models.scene.tiling import TilingConfig
from models.structures import Mesh, PointCloud

pytestmark = [
    pytest.mark.slow,  # ~15 s of CPU per test on a quiet 2-core machine, minutes under load
    pytest.mark.skipif(not weights_ready(), reason="the shipped occupancy weights are missing"),
]


def _bar(length: float) -> tuple[trimesh.Trimesh, PointCloud]:
    """A 40 x 40 mm bar ``length`` mm long along x, 20 000 surface points, no normals."""
    bar = trimesh.creation.box(extents=[length, 40.0, 40.0])
    points, _ = surface_samples(bar, 20_000, 0)
    return bar, PointCloud(points=points.astype(np.float32), units="mm")


def _run(cloud: PointCloud, resolution: int, tiling: TilingConfig):
    return reconstruct(
        cloud, ReconstructOptions(method="c2r3d-nocomplete", resolution=resolution, tiling=tiling)
    )


def test_tiled_network_matches_the_untiled_network_without_seams():
    bar, cloud = _bar(200.0)
    whole = _run(cloud, 32, TilingConfig(mode="off"))
    tiled = _run(cloud, 32, TilingConfig(mode="on", tile_cells=16))
    report = tiled.metrics["tiling"]
    assert report["tiled"] and report["plan"]["blocks"][0] >= 3  # several tiles along the bar
    # the surface sits at the weights' calibrated level (0.40), not the Hoppe field's 0.5
    assert report["level"] == pytest.approx(iso_level(get_networks("cpu")))
    assert whole.metrics["mesh"]["watertight"] and tiled.metrics["mesh"]["watertight"]
    # no seams: one outer closed piece, not one shell per tile. Averaged views can leave an
    # enclosed inner shell in the thick bar's interior, far from every input point
    # (docs/scene.md, known limits); such shells lie inside the outer piece
    pieces = sorted(tiled.mesh.to_trimesh().split(only_watertight=False), key=lambda p: -p.area)
    assert pieces[0].area > 0.7 * sum(p.area for p in pieces)
    for inner in pieces[1:]:
        assert pieces[0].contains(inner.vertices).all()
    between = compare_meshes(tiled.mesh, whole.mesh, n_samples=20_000, iou_points=20_000)
    assert between["chamfer_l1"] < 0.02 and between["iou"] > 0.7  # measured 0.0098, 0.84
    # tiling costs bounded accuracy against the true bar. Measured IoU tiled / whole: 0.80 / 0.72
    # with the step-1050 weights; 0.64 / 0.75 with the step-2500 ones, whose global context sees
    # only a tile's piece of the part (docs/scene.md, known limits)
    truth = Mesh.from_trimesh(bar, units="mm")
    tiled_iou = compare_meshes(tiled.mesh, truth, n_samples=20_000, iou_points=20_000)["iou"]
    whole_iou = compare_meshes(whole.mesh, truth, n_samples=20_000, iou_points=20_000)["iou"]
    assert tiled_iou > whole_iou - 0.15
    # scan units and frame: the bar stays where it was, with the untiled network's bounds
    # (the coarse network makes both about 14 mm too thick: a property of the weights, not tiling)
    cell = 200.0 * 1.1 / 32
    for a, b in (
        (tiled.mesh.vertices.min(axis=0), whole.mesh.vertices.min(axis=0)),
        (tiled.mesh.vertices.max(axis=0), whole.mesh.vertices.max(axis=0)),
    ):
        assert np.allclose(a, b, atol=cell)
    assert np.allclose(tiled.mesh.vertices.mean(axis=0), 0.0, atol=cell)


def test_tiled_network_holds_at_most_three_slabs_of_encoded_tiles(monkeypatch):
    _, cloud = _bar(400.0)
    live: list[int] = []
    tile = tiling_module._Tiles.tile

    def counted(self, t):
        got = tile(self, t)
        live.append(sum(v is not None for v in self.cache.values()))
        return got

    monkeypatch.setattr(tiling_module._Tiles, "tile", counted)
    out = _run(cloud, 80, TilingConfig(mode="on", tile_cells=16))
    report = out.metrics["tiling"]
    assert tuple(report["plan"]["blocks"][1:]) == (1, 1)  # one tile per slab
    assert report["providers_built"] == report["plan"]["blocks"][0] >= 5
    # memory follows the tile, not the part: encoders of older slabs are dropped (one slab is
    # one tile here, so at most three networks' encodings are alive however long the bar is)
    assert max(live) <= 3 < report["providers_built"]
    assert out.metrics["mesh"]["watertight"]
