"""refine_to_observed: vertices near the scan move onto it, the rest and the faces stay; shells
enclosed in the part that the scan never touches go; optional smoothing first.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from models.postprocess.refine import RefineConfig, drop_unseen_enclosed, refine_to_observed, vertex_normals
from models.structures import Mesh

#: the snapping passes alone (the default also drops unseen shells and smooths first)
SNAP_ONLY = RefineConfig(drop_unseen_enclosed=False, smooth_iterations=0)


def _sphere(radius: float) -> Mesh:
    m = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    return Mesh(np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64))


def _scan_of_sphere(radius: float, n: int, half: bool) -> tuple[np.ndarray, np.ndarray]:
    p = np.random.default_rng(0).normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    if half:
        p = p[p[:, 0] > 0]
    return p * radius, p  # outward normals


def test_vertex_normals_of_a_sphere_point_outwards():
    mesh = _sphere(1.0)
    n = vertex_normals(mesh.vertices, mesh.faces)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.einsum("ij,ij->i", n, mesh.vertices).min() > 0.99


def test_a_too_small_sphere_moves_onto_the_seen_half_only():
    mesh = _sphere(0.97)  # 3 % inside the true surface of radius 1
    points, normals = _scan_of_sphere(1.0, 20_000, half=True)
    refined, report = refine_to_observed(mesh, points, normals, radius=0.06, config=SNAP_ONLY)
    r_before = np.linalg.norm(mesh.vertices, axis=1)
    r_after = np.linalg.norm(refined.vertices, axis=1)
    seen = mesh.vertices[:, 0] > 0.2
    unseen = mesh.vertices[:, 0] < -0.2
    assert np.abs(r_after[seen] - 1.0).mean() < 0.005 < np.abs(r_before[seen] - 1.0).mean()
    np.testing.assert_array_equal(refined.vertices[unseen], mesh.vertices[unseen])  # far from the scan
    np.testing.assert_array_equal(refined.faces, mesh.faces)  # topology untouched: still closed
    assert refined.to_trimesh().is_watertight
    assert 0.3 < report["moved_share"] < 0.8 and report["max_move"] <= 2 * 0.06


def test_the_two_faces_of_a_thin_plate_do_not_collapse_onto_one():
    # a 0.02-thick box seen from above only: the bottom face's vertices have normals opposite to
    # every scan normal, so they stay, although they lie within the radius of the top scan
    box = trimesh.creation.box(extents=(1.0, 1.0, 0.02))
    box = box.subdivide().subdivide().subdivide()
    mesh = Mesh(np.asarray(box.vertices, np.float64), np.asarray(box.faces, np.int64))
    rng = np.random.default_rng(1)
    top = np.column_stack([rng.uniform(-0.5, 0.5, (5000, 2)), np.full(5000, 0.01)])
    refined, _ = refine_to_observed(
        mesh, top, np.tile([0.0, 0.0, 1.0], (5000, 1)), radius=0.05, config=SNAP_ONLY
    )
    bottom = mesh.vertices[:, 2] < 0
    np.testing.assert_array_equal(refined.vertices[bottom], mesh.vertices[bottom])
    assert refined.vertices[:, 2].min() == pytest.approx(-0.01)


def test_an_exact_mesh_is_left_where_it_is():
    mesh = _sphere(1.0)
    n = vertex_normals(mesh.vertices, mesh.faces)
    refined, _ = refine_to_observed(mesh, mesh.vertices.copy(), n, radius=0.05, config=SNAP_ONLY)
    assert np.abs(refined.vertices - mesh.vertices).max() < 0.01  # vertices already on the planes


def test_refine_config_refuses_nonsense():
    with pytest.raises(ValueError):
        RefineConfig(radius=0.0)
    with pytest.raises(ValueError):
        RefineConfig(min_agreeing=20, neighbours=16)
    with pytest.raises(ValueError):
        RefineConfig(iterations=0)
    with pytest.raises(ValueError):
        RefineConfig(smooth_iterations=-1)


def _with_inner_shell(inner_radius: float) -> Mesh:
    # a unit sphere with an inward-facing void of inner_radius inside: one closed mesh, two shells
    outer = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    inner = trimesh.creation.icosphere(subdivisions=2, radius=inner_radius)
    v = np.vstack([outer.vertices, inner.vertices])
    f = np.vstack([outer.faces, inner.faces[:, ::-1] + len(outer.vertices)])
    return Mesh(np.asarray(v, np.float64), np.asarray(f, np.int64))


def test_an_enclosed_shell_the_scan_never_touches_is_removed_and_the_outer_surface_stays():
    mesh = _with_inner_shell(0.3)
    points, _ = _scan_of_sphere(1.0, 5000, half=False)
    kept, dropped = drop_unseen_enclosed(mesh, points, radius=0.05)
    assert dropped == 1
    assert len(kept.faces) == 1280 and kept.to_trimesh().is_watertight  # the outer icosphere only
    assert np.abs(np.linalg.norm(kept.vertices, axis=1) - 1.0).max() < 1e-9


def test_dropping_a_shell_keeps_the_vertex_attributes_of_the_vertices_left():
    mesh = _with_inner_shell(0.3)
    radius = np.linalg.norm(mesh.vertices, axis=1)
    mesh = replace(mesh, vertex_attributes={"distance_to_scan": radius.copy(), "observed": radius > 0.5})
    points, _ = _scan_of_sphere(1.0, 5000, half=False)
    kept, dropped = drop_unseen_enclosed(mesh, points, radius=0.05)
    assert dropped == 1
    for values in kept.vertex_attributes.values():
        assert len(values) == len(kept.vertices)
    np.testing.assert_allclose(
        kept.vertex_attributes["distance_to_scan"], np.linalg.norm(kept.vertices, axis=1)
    )
    assert kept.vertex_attributes["observed"].all()


def test_an_enclosed_shell_whose_wall_was_sampled_is_kept():
    # a cloud taken from CAD with the void's wall in it: the void is real
    mesh = _with_inner_shell(0.3)
    outer, _ = _scan_of_sphere(1.0, 5000, half=False)
    wall, _ = _scan_of_sphere(0.3, 1000, half=False)
    kept, dropped = drop_unseen_enclosed(mesh, np.vstack([outer, wall]), radius=0.05)
    assert dropped == 0 and kept is mesh


def test_two_separate_parts_are_not_enclosed_and_both_stay():
    a = trimesh.creation.icosphere(subdivisions=2, radius=0.4)
    b = a.copy()
    b.apply_translation([2.0, 0.0, 0.0])
    both = trimesh.util.concatenate([a, b])
    mesh = Mesh(np.asarray(both.vertices, np.float64), np.asarray(both.faces, np.int64))
    kept, dropped = drop_unseen_enclosed(mesh, np.zeros((10, 3)) + 5.0, radius=0.05)  # nothing seen
    assert dropped == 0 and kept is mesh


def test_refine_by_default_drops_the_unseen_shell_and_smooths_first():
    mesh = _with_inner_shell(0.3)
    points, normals = _scan_of_sphere(1.0, 20_000, half=False)
    plain, report = refine_to_observed(mesh, points, normals, radius=0.06, config=SNAP_ONLY)
    assert len(plain.faces) == len(mesh.faces) and report["dropped_enclosed"] == 0
    assert report["smooth_iterations"] == 0
    cleaned, report = refine_to_observed(mesh, points, normals, radius=0.06)
    assert report["dropped_enclosed"] == 1 and report["smooth_iterations"] == 5
    assert len(cleaned.faces) == 1280 and cleaned.to_trimesh().is_watertight
    # smoothing shrinks nothing away: the seen sphere is back on the scan after the passes
    assert np.abs(np.linalg.norm(cleaned.vertices, axis=1) - 1.0).mean() < 0.01
