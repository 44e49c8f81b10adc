import numpy as np
import pytest

from models.errors import InvalidInput
from models.preprocess import validate_geometry


def _code(points, **kw):
    with pytest.raises(InvalidInput) as info:
        validate_geometry(points, **kw)
    return info.value.code


def test_validate_geometry_accepts_a_noisy_cube_in_any_units():
    p = np.random.default_rng(0).uniform(-1, 1, size=(200, 3))
    validate_geometry(p)
    validate_geometry(p * 1e-3)  # metres -> km: still a volume
    validate_geometry(p * 1e4 + 5e4)


@pytest.mark.parametrize(
    "points, code",
    [
        (np.zeros((0, 3)), "no_points"),
        (np.full((50, 3), np.nan), "all_non_finite"),
        (np.r_[np.random.default_rng(0).normal(size=(10, 3)), np.full((40, 3), np.inf)], "too_few_points"),
        (np.tile([[1.5, -2.0, 3.0]], (50, 1)), "degenerate_points"),
        (np.outer(np.linspace(0, 10, 50), [1.0, 2.0, 3.0]) + 7.0, "collinear_points"),
    ],
)
def test_validate_geometry_codes(points, code):
    assert _code(points) == code


def test_validate_geometry_coplanar_tilted_plane_even_with_float32_roundoff():
    rng = np.random.default_rng(1)
    uv = rng.uniform(-1, 1, size=(500, 2))
    e1, e2 = np.array([1.0, 1.0, 0.0]) / np.sqrt(2), np.array([0.0, 0.6, 0.8])
    p = (uv[:, :1] * e1 + uv[:, 1:] * e2 + [0.3, 0.1, 0.2]).astype(np.float32)
    assert _code(p) == "coplanar_points"
    # the same plane with 0.1 % thickness is a (thin) volume
    p2 = p + rng.normal(scale=1e-3, size=(500, 1)) * np.cross(e1, e2)
    validate_geometry(p2)


def test_validate_geometry_min_points_is_configurable():
    p = np.random.default_rng(2).normal(size=(10, 3))
    assert _code(p) == "too_few_points"
    validate_geometry(p, min_points=4)
