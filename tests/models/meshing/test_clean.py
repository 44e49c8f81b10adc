import numpy as np
import trimesh

from models.meshing import clean_mesh, drop_enclosed_cavities, is_watertight
from models.ops.topology import signed_volume
from models.structures import Mesh


def _sphere(radius=1.0, center=(0, 0, 0), sub=3):
    m = trimesh.creation.icosphere(subdivisions=sub, radius=radius)
    return np.asarray(m.vertices) + center, np.asarray(m.faces, dtype=np.int64)


def _concat(*parts):
    vs, fs, off = [], [], 0
    for v, f in parts:
        vs.append(v)
        fs.append(f + off)
        off += len(v)
    return Mesh(np.concatenate(vs), np.concatenate(fs))


def test_clean_mesh_drops_small_components_and_keeps_units():
    big = _sphere(1.0)
    crumb = _sphere(0.05, center=(3, 0, 0), sub=1)
    mesh = _concat(big, crumb)
    out = clean_mesh(Mesh(mesh.vertices, mesh.faces, units="mm"), min_component_share=0.01)
    assert len(out.faces) == len(big[1]) and out.units == "mm"
    assert np.linalg.norm(out.vertices, axis=1).max() < 1.0 + 1e-9


def test_clean_mesh_repairs_random_flips_and_inside_out_winding():
    v, f = _sphere()
    rng = np.random.default_rng(0)
    bad = f.copy()
    flip = rng.random(len(f)) < 0.3
    bad[flip] = bad[flip][:, ::-1]
    assert not is_watertight(Mesh(v, bad))
    out = clean_mesh(Mesh(v, bad))
    assert is_watertight(out) and signed_volume(out.vertices, out.faces) > 0
    inverted = clean_mesh(Mesh(v, f[:, ::-1].copy()))
    assert signed_volume(inverted.vertices, inverted.faces) > 0


def test_clean_mesh_welds_a_triangle_soup():
    b = trimesh.creation.box()
    soup = Mesh(b.vertices[b.faces].reshape(-1, 3), np.arange(36).reshape(12, 3))
    out = clean_mesh(soup)
    assert len(out.vertices) == 8 and is_watertight(out)


def test_clean_mesh_orients_a_cavity_wall_inward():
    # a hollow ball: outer shell outward, inner shell facing the cavity (negative volume)
    outer, inner = _sphere(1.0), _sphere(0.5)
    shell = _concat(outer, (inner[0], inner[1]))  # both wound outward: the cavity is wrong
    out = clean_mesh(shell)
    total = signed_volume(out.vertices, out.faces)
    expected = 4 / 3 * np.pi * (1.0 - 0.125)
    assert abs(total - expected) / expected < 0.05


def test_an_enclosed_cavity_is_filled_and_a_separate_body_kept():
    outer, inner = _sphere(1.0), _sphere(0.5)
    hollow = clean_mesh(_concat(outer, (inner[0], inner[1])))
    solid = drop_enclosed_cavities(hollow)
    assert is_watertight(solid)
    expected = 4 / 3 * np.pi
    assert abs(signed_volume(solid.vertices, solid.faces) - expected) / expected < 0.05
    # a second body beside the first is not a cavity
    beside = _sphere(0.5)
    two = clean_mesh(_concat(outer, (beside[0] + [3.0, 0.0, 0.0], beside[1])))
    assert len(drop_enclosed_cavities(two).faces) == len(two.faces)
