import json

import numpy as np
import pytest

from models.errors import InvalidInput
from models.metrics import compare_meshes
from models.structures import Mesh
from tests.models.metrics.conftest import box


def test_compare_meshes_identical_meshes_are_perfect(unit_sphere):
    m = compare_meshes(unit_sphere, unit_sphere, n_samples=20_000, iou_points=20_000)
    assert m["chamfer_l1"] == 0.0 and m["chamfer_l2"] == 0.0 and m["hausdorff"] == 0.0
    assert m["fscore@0.005"] == 1.0 and m["fscore@0.01"] == 1.0
    assert m["normal_consistency"] == pytest.approx(1.0, abs=1e-9)
    assert m["iou"] == 1.0 and m["iou_watertight"] is True
    json.dumps(m)  # plain JSON types only


def test_compare_meshes_concentric_spheres_known_answers(unit_sphere):
    big = Mesh(unit_sphere.vertices * 1.1, unit_sphere.faces)
    m = compare_meshes(unit_sphere, big, normalise="none", taus=(0.05, 0.15), iou_points=200_000)
    # every point is 0.1 from the other sphere; nearest-sample offsets add < 1e-3 at 100k samples
    assert m["chamfer_l1"] == pytest.approx(0.1, abs=1e-3)
    assert m["chamfer_l2"] == pytest.approx(0.01, abs=3e-4)
    assert m["hausdorff"] == pytest.approx(0.1, abs=5e-3)
    assert m["fscore@0.05"] == 0.0 and m["fscore@0.15"] == 1.0
    # the icosphere's facet error cancels: both solids are scaled copies, volume ratio 1.1^3
    assert m["iou"] == pytest.approx(1 / 1.331, abs=0.01)


def test_compare_meshes_unit_cube_divides_by_reference_longest_side(unit_sphere):
    big = Mesh(unit_sphere.vertices * 1.1, unit_sphere.faces)
    m = compare_meshes(unit_sphere, big, n_samples=50_000, iou_points=0)
    assert m["scale"] == pytest.approx(2.2, rel=1e-3)
    assert m["chamfer_l1"] == pytest.approx(0.1 / 2.2, abs=1e-3 / 2.2)
    assert m["iou"] is None
    # units do not matter after normalisation: the same pair in millimetres far from the origin
    mm = compare_meshes(
        Mesh(unit_sphere.vertices * 1000 + 5e4, unit_sphere.faces),
        Mesh(big.vertices * 1000 + 5e4, big.faces),
        n_samples=50_000,
        iou_points=0,
    )
    assert mm["chamfer_l1"] == pytest.approx(m["chamfer_l1"], rel=1e-4)


def test_compare_meshes_half_overlapping_cubes_iou_one_third():
    a = box([0, 0, 0], [1, 1, 1])
    b = box([0.5, 0, 0], [1.5, 1, 1])
    m = compare_meshes(a, b, n_samples=20_000, iou_points=200_000)
    assert m["iou"] == pytest.approx(1 / 3, abs=0.01)
    # the shared faces (y, z sides of the overlap) agree: precision well below 1 but above 0
    assert 0.2 < m["precision@0.01"] < 0.9


def test_compare_meshes_inside_out_mesh_encloses_nothing_but_keeps_normal_consistency(unit_sphere):
    flipped = Mesh(unit_sphere.vertices, unit_sphere.faces[:, ::-1].copy())
    m = compare_meshes(flipped, unit_sphere, n_samples=10_000, iou_points=20_000)
    # winding number of an inside-out mesh is -1: it encloses nothing
    assert m["iou"] == 0.0
    assert m["normal_consistency"] == pytest.approx(1.0, abs=1e-3)  # |dot| ignores orientation


def test_compare_meshes_rejects_empty_and_unknown_normalise(unit_sphere):
    empty = Mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    with pytest.raises(InvalidInput) as info:
        compare_meshes(empty, unit_sphere)
    assert info.value.code == "empty_mesh"
    with pytest.raises(InvalidInput) as info:
        compare_meshes(unit_sphere, unit_sphere, normalise="bbox-diag")
    assert info.value.code == "invalid_option"
