"""Surface and occupancy samples: on the surface, labelled exactly, in the documented order."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from models.data.parts import make_part
from models.data.sampling import inside, occupancy_samples, surface_samples, winding_inside


def _box(extents=(120.0, 80.0, 40.0)) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents)


def test_surface_samples_lie_on_a_box_with_outward_unit_normals():
    pts, nrm = surface_samples(_box(), 5000, seed=0)
    assert pts.shape == (5000, 3) and pts.dtype == np.float32
    sdf = np.max(np.abs(pts.astype(np.float64)) - (60.0, 40.0, 20.0), axis=1)
    assert np.abs(sdf).max() < 1e-4
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-5)
    assert (np.einsum("ij,ij->i", nrm, pts) > 0).all()  # outward for a box centred on the origin


def test_surface_samples_are_area_uniform():
    # the two 120 x 80 faces hold 120*80 / total area of the samples
    pts, _ = surface_samples(_box(), 40_000, seed=1)
    share = (np.abs(np.abs(pts[:, 2]) - 20.0) < 1e-4).mean()
    expected = 2 * 120 * 80 / (2 * (120 * 80 + 120 * 40 + 80 * 40))
    assert share == pytest.approx(expected, abs=0.01)


def test_occupancy_samples_box_labels_match_the_analytic_inside_test():
    pts, occ = occupancy_samples(_box(), 20_000, 20_000, seed=2)
    analytic = (np.abs(pts.astype(np.float64)) < (60.0, 40.0, 20.0)).all(axis=1)
    assert (occ == analytic).mean() >= 0.999


@pytest.mark.parametrize("family, seed", [("gear", 1), ("valve_body", 2), ("pipe_run", 3), ("housing", 4)])
def test_occupancy_labels_agree_with_winding_number_on_parts(family, seed):
    mesh = make_part(family, seed)
    pts, occ = occupancy_samples(mesh, 6000, 6000, seed=seed)
    ref = winding_inside(mesh, pts)
    assert (occ == ref).mean() >= 0.999
    assert 0.02 < occ.mean() < 0.98  # both classes present


def test_occupancy_samples_order_uniform_then_near_surface_scales():
    mesh = _box()
    sig = (0.005, 0.05)
    pts, occ = occupancy_samples(mesh, 3000, 4000, sigma=sig, seed=3, padding=0.1)
    assert pts.shape == (7000, 3) and occ.shape == (7000,) and occ.dtype == bool
    pad = 0.1 * 120.0
    uni = pts[:3000]
    assert (np.abs(uni) <= np.array([60, 40, 20]) + pad + 1e-3).all()
    d = np.abs(np.max(np.abs(pts[3000:].astype(np.float64)) - (60.0, 40.0, 20.0), axis=1))
    fine, coarse = d[:2000], d[2000:]
    # offsets scale with sigma x largest extent: the first scale hugs the surface, the second less so
    assert np.median(fine) < 0.005 * 120 * 1.5
    assert np.median(coarse) > 3 * np.median(fine)


def test_occupancy_samples_deterministic_by_seed():
    mesh = make_part("flange", 0)
    a = occupancy_samples(mesh, 1000, 1000, seed=7)
    b = occupancy_samples(mesh, 1000, 1000, seed=7)
    c = occupancy_samples(mesh, 1000, 1000, seed=8)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_inside_of_no_points_is_empty():
    assert inside(_box(), np.zeros((0, 3))).shape == (0,)
