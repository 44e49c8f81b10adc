import numpy as np
import trimesh

from models.baselines.implicit import HoppeOccupancy, reconstruct_hoppe
from models.data.sampling import surface_samples
from models.meshing import is_watertight
from models.methods import GridOptions
from models.metrics import compare_meshes
from models.structures import Mesh, PointCloud


def _sphere_points(n=4000, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return (0.8 * v).astype(np.float32), v.astype(np.float32)


def test_hoppe_signed_distance_of_a_sphere_is_radial():
    p, n = _sphere_points()
    field = HoppeOccupancy(p, n)
    q = np.array([[0, 0, 0], [0.5, 0, 0], [0, 0.9, 0], [0, 0, 1.2]], dtype=np.float32)
    sdf = field.signed_distance(q)
    assert np.allclose(sdf[1:3], [-0.3, 0.1], atol=0.02)
    occ = field(q)
    assert occ[0] > 0.99 and occ[1] > 0.99 and occ[2] < 0.01 and occ[3] < 0.01


def test_hoppe_box_caps_a_scan_open_at_the_bottom():
    p, n = _sphere_points(6000)
    keep = p[:, 2] > -0.4  # the cap below z = -0.4 was never scanned
    field = HoppeOccupancy(p[keep], n[keep])
    assert field(np.array([[0, 0, -0.3]], dtype=np.float32))[0] > 0.5
    assert field(np.array([[0, 0, -0.6]], dtype=np.float32))[0] < 0.5  # not extruded downwards


def test_reconstruct_hoppe_box_is_watertight_and_close():
    box = trimesh.creation.box((1.2, 0.8, 0.5))
    p, n = surface_samples(box, 20000, 0)
    cloud = PointCloud(points=p.astype(np.float32), normals=n.astype(np.float32))
    mesh = reconstruct_hoppe(cloud, GridOptions(resolution=64))
    assert is_watertight(mesh)
    m = compare_meshes(mesh, Mesh.from_trimesh(box), n_samples=20000, iou_points=20000)
    assert m["iou"] > 0.9 and m["chamfer_l1"] < 0.01
