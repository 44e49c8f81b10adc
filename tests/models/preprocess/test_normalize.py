import numpy as np
import pytest

from models.errors import InvalidInput
from models.preprocess import normalize_unit_sphere
from models.structures import Mesh, PointCloud


def test_normalize_unit_sphere_round_trip_restores_frame_and_units():
    rng = np.random.default_rng(0)
    # millimetre part far from the origin, float32 as the readers deliver it
    p = (rng.uniform(-40, 40, size=(1000, 3)) + [1200.0, -300.0, 55.0]).astype(np.float32)
    scanners = np.array([[1300.0, 0.0, 0.0]], dtype=np.float32)
    cloud = PointCloud(p, units="mm", scanner_positions=scanners)
    out, tf = normalize_unit_sphere(cloud, margin=0.1)
    r = np.linalg.norm(out.points.astype(np.float64), axis=1)
    assert r.max() == pytest.approx(0.9, rel=1e-5)
    assert out.units == "mm"
    back = tf.inverse_points(out.points)
    # float32 normalised coordinates: error ~ 1e-7 of the radius (~70 mm)
    np.testing.assert_allclose(back, p, atol=1e-4)
    np.testing.assert_allclose(tf.inverse_points(out.scanner_positions), scanners, atol=1e-3)
    mesh = tf.inverse_mesh(Mesh(out.points.astype(np.float64), np.zeros((0, 3), np.int64)), units="mm")
    np.testing.assert_allclose(mesh.vertices, p, atol=1e-4)


def test_normalize_unit_sphere_centres_on_bbox():
    p = np.array([[0, 0, 0], [10, 0, 0], [0, 4, 0], [0, 0, 2], [1, 1, 1]], dtype=np.float32)
    out, tf = normalize_unit_sphere(PointCloud(p))
    np.testing.assert_allclose(tf.center, [5, 2, 1])
    assert np.linalg.norm(out.points, axis=1).max() == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize(
    "points, code", [(np.zeros((0, 3)), "no_points"), (np.ones((5, 3)), "degenerate_points")]
)
def test_normalize_unit_sphere_rejects_empty_and_degenerate(points, code):
    with pytest.raises(InvalidInput) as info:
        normalize_unit_sphere(PointCloud(points.astype(np.float32)))
    assert info.value.code == code
