"""CSG helpers: conversions keep volume and watertightness, axes and extrusions point where documented."""

from __future__ import annotations

import math

import numpy as np
import pytest
from manifold3d import CrossSection

from models.data.csg import (
    box,
    cylinder,
    extrude_yz,
    revolve_profile,
    slot,
    subtract,
    to_trimesh,
    tube,
    union,
)


def test_to_trimesh_box_is_watertight_with_exact_volume():
    mesh = to_trimesh(box((30.0, 20.0, 10.0), (1.0, 2.0, 3.0)))
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(6000.0, rel=1e-9)
    assert np.allclose(mesh.bounds, [[-14, -8, -2], [16, 12, 8]])


@pytest.mark.parametrize("axis, index", [("x", 0), ("y", 1), ("z", 2)])
def test_cylinder_runs_along_the_requested_axis(axis, index):
    mesh = to_trimesh(cylinder(5.0, 40.0, axis=axis))
    assert mesh.extents[index] == pytest.approx(40.0)
    assert np.delete(mesh.extents, index) == pytest.approx([10.0, 10.0], abs=0.05)


def test_tube_volume_matches_the_annulus_within_faceting():
    mesh = to_trimesh(tube(20.0, 15.0, 100.0))
    exact = math.pi * (20.0**2 - 15.0**2) * 100.0
    assert mesh.volume == pytest.approx(exact, rel=0.01)
    assert mesh.body_count == 1 and mesh.is_watertight


def test_revolve_profile_accepts_either_winding():
    a = to_trimesh(revolve_profile([(5, 0), (10, 0), (10, 8), (5, 8)]))
    b = to_trimesh(revolve_profile([(5, 8), (10, 8), (10, 0), (5, 0)]))
    assert a.volume == pytest.approx(b.volume) and a.volume > 0


def test_extrude_yz_maps_section_axes_to_y_and_z():
    section = CrossSection.square((10.0, 30.0))  # 10 along y, 30 along z
    mesh = to_trimesh(extrude_yz(section, 50.0))
    assert mesh.extents == pytest.approx([50.0, 10.0, 30.0])
    assert mesh.bounds[0, 0] == pytest.approx(-25.0)


def test_subtract_and_union_of_cutters_make_a_through_slot_plate():
    plate = box((100.0, 60.0, 10.0))
    cut = subtract(plate, [slot(40.0, 8.0, 30.0, (0, 0, 0)), cylinder(3.0, 30.0, (40, 20, 0))])
    mesh = to_trimesh(cut)
    slot_area = 32.0 * 8.0 + math.pi * 16.0
    assert mesh.volume == pytest.approx(60000.0 - 10.0 * (slot_area + math.pi * 9.0), rel=0.005)
    assert to_trimesh(union([plate, box((10, 10, 10), (0, 0, 9))])).body_count == 1
