"""Provenance: every vertex gets distance_to_scan (scan units) and an observed flag."""

from __future__ import annotations

import numpy as np
import trimesh

from models.completion.provenance import annotate, observed_tau, provenance_summary, vertex_areas
from models.structures import Mesh


def _sphere() -> Mesh:
    return Mesh.from_trimesh(trimesh.creation.icosphere(subdivisions=4), units="mm")


def _upper_scan(n: int = 5000) -> np.ndarray:
    p = np.random.default_rng(0).normal(size=(n, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p[p[:, 2] > 0].astype(np.float32)


def test_annotate_flags_scanned_half_observed_and_other_half_inferred():
    mesh = annotate(_sphere(), _upper_scan())
    obs = mesh.vertex_attributes["observed"].astype(bool)
    z = mesh.vertices[:, 2]
    assert obs[z > 0.1].mean() > 0.99
    assert not obs[z < -0.3].any()
    assert mesh.vertex_attributes["distance_to_scan"].shape == (len(mesh.vertices),)


def test_annotate_distance_is_in_scan_units():
    scan = _upper_scan()
    a = annotate(_sphere(), scan, scale=1.0).vertex_attributes["distance_to_scan"]
    b = annotate(_sphere(), scan, scale=0.01).vertex_attributes["distance_to_scan"]
    assert np.allclose(b, a * 100.0, rtol=1e-5)
    assert a.max() > 0.9  # the bottom pole is ~1 unit from the scanned half


def test_observed_tau_grows_with_sparser_scans():
    assert observed_tau(_upper_scan(20000)) < observed_tau(_upper_scan(500))


def test_provenance_summary_shares_of_half_scanned_sphere():
    s = provenance_summary(annotate(_sphere(), _upper_scan()))
    assert 0.45 < s["observed_surface_share"] < 0.6
    assert 0.45 < s["observed_vertex_share"] < 0.6


def test_provenance_summary_none_without_attributes():
    assert provenance_summary(_sphere()) is None


def test_vertex_areas_sum_to_mesh_area():
    mesh = _sphere()
    assert np.isclose(vertex_areas(mesh).sum(), mesh.to_trimesh().area)
