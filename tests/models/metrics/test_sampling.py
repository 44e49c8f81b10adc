import numpy as np

from models.metrics import sample_surface
from models.structures import Mesh


def test_sample_surface_on_sphere_with_outward_normals(unit_sphere):
    p, n = sample_surface(unit_sphere, 5000, seed=1)
    r = np.linalg.norm(p, axis=1)
    assert p.shape == n.shape == (5000, 3)
    assert r.max() <= 1 + 1e-9 and r.min() > 0.99
    assert (np.einsum("ij,ij->i", n, p / r[:, None]) > 0.99).all()
    p2, _ = sample_surface(unit_sphere, 5000, seed=1)
    np.testing.assert_array_equal(p, p2)


def test_sample_surface_is_area_weighted():
    # two triangles of area 0.5 and 4.5 (one at x=10): 10 % / 90 % of the samples
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [10, 0, 0], [13, 0, 0], [10, 3, 0]], dtype=float)
    mesh = Mesh(v, np.array([[0, 1, 2], [3, 4, 5]]))
    p, _ = sample_surface(mesh, 20_000, seed=0)
    assert abs((p[:, 0] < 5).mean() - 0.1) < 0.01
