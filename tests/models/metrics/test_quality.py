import numpy as np
import pytest
import trimesh

from models.metrics import mesh_quality
from models.structures import Mesh
from tests.models.metrics.conftest import box


def test_mesh_quality_closed_sphere(unit_sphere):
    q = mesh_quality(unit_sphere)
    assert q["watertight"] and q["manifold"] and q["components"] == 1
    assert q["euler_characteristic"] == 2 and q["genus"] == 0
    assert q["volume"] == pytest.approx(4 / 3 * np.pi, rel=0.01)
    assert q["area"] == pytest.approx(4 * np.pi, rel=0.01)


def test_mesh_quality_torus_has_genus_one():
    q = mesh_quality(Mesh.from_trimesh(trimesh.creation.torus(1.0, 0.3)))
    assert q["watertight"] and q["euler_characteristic"] == 0 and q["genus"] == 1


def test_mesh_quality_open_flipped_and_split_meshes(unit_sphere):
    holed = mesh_quality(Mesh(unit_sphere.vertices, unit_sphere.faces[1:]))
    assert not holed["watertight"] and holed["boundary_edges"] == 3 and holed["genus"] is None
    flipped = mesh_quality(Mesh(unit_sphere.vertices, unit_sphere.faces[:, ::-1].copy()))
    assert flipped["volume"] < 0
    a, b = box([0, 0, 0], [1, 1, 1]), box([3, 0, 0], [4, 1, 1])
    two = Mesh(np.r_[a.vertices, b.vertices], np.r_[a.faces, b.faces + len(a.vertices)])
    q = mesh_quality(two)
    assert q["components"] == 2 and q["euler_characteristic"] == 4 and q["watertight"]


def test_mesh_quality_welds_unshared_vertices_and_detects_non_manifold_edges():
    b = trimesh.creation.box()
    soup = Mesh(b.vertices[b.faces].reshape(-1, 3), np.arange(36).reshape(12, 3))
    assert mesh_quality(soup)["watertight"]
    fin = Mesh(
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], dtype=float),
        np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]]),
    )
    q = mesh_quality(fin)
    assert not q["manifold"] and not q["watertight"]
