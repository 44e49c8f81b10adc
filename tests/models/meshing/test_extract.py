import numpy as np
import pytest

from models.errors import InvalidInput, ReconstructionFailed
from models.meshing import MeshingConfig, extract_coarse_to_fine, extract_dense, is_watertight
from models.metrics import compare_meshes, mesh_quality
from tests.models.meshing.shapes import SHAPES, Counting, box, sphere, thin_plate

CFG = MeshingConfig(resolution=128, base_resolution=32)


@pytest.fixture(scope="module")
def extracted():
    """Both extractions of every analytic shape, computed once (about 3 s in all)."""
    out = {}
    for name, fn in SHAPES.items():
        dense_fn, c2f_fn = Counting(fn), Counting(fn)
        out[name] = (extract_dense(dense_fn, CFG), extract_coarse_to_fine(c2f_fn, CFG), dense_fn, c2f_fn)
    return out


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_extract_coarse_to_fine_same_surface_as_dense_with_far_fewer_queries(extracted, name):
    dense, c2f, dense_fn, c2f_fn = extracted[name]
    m = compare_meshes(c2f.mesh, dense.mesh, n_samples=30_000, iou_points=0)
    assert m["chamfer_l1"] < 1e-3  # fraction of the bounding box's longest side
    assert dense.n_queries == 129**3 == sum(dense_fn.calls)
    assert c2f.n_queries == sum(c2f_fn.calls)
    assert c2f.n_queries * 4 < dense.n_queries  # measured 5.7x (sphere) to 9.4x (torus)
    assert max(c2f_fn.calls) <= CFG.chunk_size and max(dense_fn.calls) <= CFG.chunk_size


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_extract_meshes_are_watertight_and_wound_outward(extracted, name):
    for result in extracted[name][:2]:
        q = mesh_quality(result.mesh)
        assert is_watertight(result.mesh) and q["manifold"] and q["components"] == 1
        assert q["volume"] > 0
        assert q["genus"] == (1 if name == "torus" else 0)


def test_extract_sphere_surface_is_where_the_occupancy_changes(extracted):
    dense, c2f = extracted["sphere"][:2]
    cell = 2 * CFG.half_extent / CFG.resolution
    for result in (dense, c2f):
        r = np.linalg.norm(result.mesh.vertices, axis=1)
        assert np.abs(r - 0.8).max() < cell
        assert mesh_quality(result.mesh)["volume"] == pytest.approx(4 / 3 * np.pi * 0.8**3, rel=0.02)


def test_extract_box_touching_the_grid_is_closed_by_the_padding():
    big = MeshingConfig(resolution=32, base_resolution=8, half_extent=1.0)
    for extract in (extract_dense, extract_coarse_to_fine):
        mesh = extract(lambda p: box(p, half=(1.5, 0.5, 0.5)), big).mesh
        assert is_watertight(mesh)
        assert mesh.vertices[:, 0].max() == pytest.approx(1.0, abs=2 / 32)


def test_extract_coarse_to_fine_dilation_keeps_a_thin_tilted_plate():
    # without the one-cell dilation this gives Chamfer 3.8e-3 (parts of the plate are lost)
    dense = extract_dense(thin_plate, CFG)
    c2f = extract_coarse_to_fine(thin_plate, CFG)
    m = compare_meshes(c2f.mesh, dense.mesh, n_samples=30_000, iou_points=0)
    assert m["chamfer_l1"] < 1e-3
    assert is_watertight(c2f.mesh)
    assert c2f.n_queries * 10 < dense.n_queries


def test_extract_coarse_to_fine_deeper_refinement_saves_more():
    cfg = MeshingConfig(resolution=128, base_resolution=16)
    c2f = extract_coarse_to_fine(sphere, cfg)
    assert [lv["resolution"] for lv in c2f.levels] == [16, 32, 64, 128]
    assert c2f.n_queries == sum(lv["queries"] for lv in c2f.levels)
    assert is_watertight(c2f.mesh)


def test_extract_rejects_bad_resolution_and_bad_occupancies():
    with pytest.raises(InvalidInput) as info:
        extract_coarse_to_fine(sphere, MeshingConfig(resolution=96, base_resolution=32))
    assert info.value.code == "invalid_option"
    small = MeshingConfig(resolution=16, base_resolution=8)
    with pytest.raises(ReconstructionFailed):
        extract_dense(lambda p: np.zeros(len(p), np.float32), small)
    with pytest.raises(ReconstructionFailed):
        extract_coarse_to_fine(lambda p: np.zeros(len(p) - 1, np.float32), small)
    with pytest.raises(ReconstructionFailed):
        extract_dense(lambda p: np.full(len(p), np.nan, np.float32), small)


def block_with_a_slot(width: float):
    """Occupancy of a 1.2-wide block pierced along z by a square slot ``width`` wide (genus 1)."""

    def occupancy(points: np.ndarray) -> np.ndarray:
        inside_block = (np.abs(points) <= 0.6).all(axis=1)
        in_slot = (np.abs(points[:, 0]) < width / 2) & (np.abs(points[:, 1]) < width / 2)
        return (inside_block & ~in_slot).astype(np.float32)

    return occupancy


def genus_of(mesh) -> int:
    import trimesh

    return int(round(1 - trimesh.Trimesh(mesh.vertices, mesh.faces, process=True).euler_number / 2))


def test_closing_fills_a_tunnel_narrower_than_its_cells_and_keeps_a_wide_one():
    config = MeshingConfig(resolution=64, base_resolution=16)
    cell = 2 * config.half_extent / config.resolution
    narrow, wide = block_with_a_slot(1.5 * cell), block_with_a_slot(12 * cell)
    assert genus_of(extract_dense(narrow, config).mesh) == 1
    closed = MeshingConfig(resolution=64, base_resolution=16, closing_cells=3)
    assert genus_of(extract_dense(narrow, closed).mesh) == 0
    kept = extract_dense(wide, closed).mesh
    assert genus_of(kept) == 1 and is_watertight(kept)
