import numpy as np
import trimesh

from models.postprocess import check_holes, fill_simple_holes
from models.structures import Mesh


def _sphere() -> Mesh:
    tm = trimesh.creation.icosphere(3)
    return Mesh(np.asarray(tm.vertices), np.asarray(tm.faces))


def test_check_holes_closed_sphere_is_watertight_with_volume():
    rep = check_holes(_sphere())
    assert rep.watertight and rep.boundary_edges == 0 and rep.non_manifold_edges == 0
    assert rep.components == 1
    assert abs(rep.volume - 4 / 3 * np.pi) < 0.05


def test_check_holes_counts_the_rim_of_a_removed_face():
    s = _sphere()
    rep = check_holes(Mesh(s.vertices, s.faces[1:]))
    assert not rep.watertight and rep.boundary_edges == 3 and rep.volume is None


def test_check_holes_counts_a_pinch_as_non_manifold():
    s = _sphere()
    rep = check_holes(Mesh(s.vertices, np.concatenate([s.faces, s.faces[:1]])))
    assert not rep.watertight and rep.non_manifold_edges == 3


def test_check_holes_sees_through_duplicated_vertices():
    # unmerged vertices hide nothing: a triangle soup of a closed sphere is still closed
    s = _sphere()
    soup = Mesh(s.vertices[s.faces].reshape(-1, 3), np.arange(3 * len(s.faces)).reshape(-1, 3))
    assert check_holes(soup).watertight


def test_fill_simple_holes_closes_one_missing_face():
    s = _sphere()
    repaired = fill_simple_holes(Mesh(s.vertices, s.faces[1:]))
    assert check_holes(repaired).watertight
