"""Hypothesis properties (issue table row 6): the normalisation round trip, translation and scale
invariance of the normalised frame the pipeline works in, Chamfer symmetry, typed errors (never
NaN) for degenerate input.
"""

from __future__ import annotations

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra.numpy import arrays  # noqa: E402

from models.completion.complete import chamfer  # noqa: E402
from models.errors import InvalidInput  # noqa: E402
from models.preprocess.normalize import normalize_unit_sphere  # noqa: E402
from models.structures import PointCloud  # noqa: E402

PROPERTY = settings(max_examples=60, deadline=None, derandomize=True)

coords = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False, width=32)
unit_clouds = arrays(np.float32, st.tuples(st.integers(3, 200), st.just(3)), elements=coords).filter(
    lambda p: float(np.ptp(p, axis=0).max()) > 1e-3  # not (nearly) a single point
)
scales = st.floats(1e-3, 1e4)
offsets = arrays(np.float64, 3, elements=st.floats(-1e4, 1e4))


def cloud(points) -> PointCloud:
    return PointCloud(points=np.asarray(points, dtype=np.float32), units="mm")


def stored(points: np.ndarray, scale: float, offset: np.ndarray) -> np.ndarray:
    """``points * scale + offset`` as a scan stores it (float32)."""
    return (points.astype(np.float64) * scale + offset).astype(np.float32)


def collapses_to_one_point(points: np.ndarray) -> bool:
    """Float32 storage far from the origin can round a tiny cloud to a single point."""
    return float(np.ptp(points, axis=0).max()) == 0.0


def assert_degenerate(points: np.ndarray) -> None:
    with pytest.raises(InvalidInput) as err:
        normalize_unit_sphere(cloud(points))
    assert err.value.code == "degenerate_points"


# a cloud of extent 2e-6 after scaling lands within one float32 step of 1e4
COLLAPSING = (
    np.array([[0.0, 0.0, 0.0], [2e-3, 0.0, 0.0], [0.0, 2e-3, 0.0]], np.float32),
    1e-3,
    np.full(3, 1e4),
)


@PROPERTY
@given(unit_clouds, scales, offsets, st.floats(0.0, 0.5))
@example(*COLLAPSING, 0.0)
def test_normalisation_round_trip_within_1e5_of_the_scale(points, scale, offset, margin):
    source = stored(points, scale, offset)
    if collapses_to_one_point(source):
        assert_degenerate(source)
        return
    normalised, transform = normalize_unit_sphere(cloud(source), margin=margin)
    assert np.isfinite(normalised.points).all()
    radius = np.linalg.norm(normalised.points.astype(np.float64), axis=1).max()
    assert abs(radius - (1.0 - margin)) < 1e-5
    restored = transform.inverse_points(normalised.points)
    extent = float(np.ptp(source.astype(np.float64), axis=0).max())
    assert np.abs(restored - source).max() <= 1e-5 * max(extent, np.abs(source).max() * 1e-2)


@PROPERTY
@given(unit_clouds, scales, offsets)
@example(*COLLAPSING)
def test_normalised_frame_is_translation_and_scale_invariant(points, scale, offset):
    base, base_t = normalize_unit_sphere(cloud(points))
    moved = stored(points, scale, offset)
    if collapses_to_one_point(moved):
        assert_degenerate(moved)
        return
    other, other_t = normalize_unit_sphere(cloud(moved))
    # float32 storage of the moved cloud limits the agreement to its relative precision
    tolerance = 1e-5 + 4 * np.finfo(np.float32).eps * (
        np.abs(offset).max() / (scale * np.ptp(points, axis=0).max()) + 1
    )
    assert np.abs(other.points - base.points).max() <= tolerance
    assert abs(other_t.scale * scale / base_t.scale - 1.0) <= 1e-4 + tolerance


@PROPERTY
@given(unit_clouds, unit_clouds)
def test_chamfer_is_symmetric_and_zero_on_itself(a, b):
    ab, ba = chamfer(a, b), chamfer(b, a)
    assert ab["cd_l1"] == pytest.approx(ba["cd_l1"], rel=1e-6, abs=1e-9)
    assert ab["cd_l2"] == pytest.approx(ba["cd_l2"], rel=1e-6, abs=1e-9)
    assert chamfer(a, a)["cd_l1"] == pytest.approx(0.0, abs=1e-7)


@PROPERTY
@given(
    arrays(np.float32, 3, elements=coords),
    st.integers(1, 50),
    st.sampled_from(["identical", "nan", "empty"]),
)
def test_degenerate_clouds_raise_a_typed_error_never_nan(point, n, kind):
    points = {
        "identical": np.repeat(point[None], n, axis=0),
        "nan": np.full((n, 3), np.nan, dtype=np.float32),
        "empty": np.zeros((0, 3), dtype=np.float32),
    }[kind]
    with pytest.raises(InvalidInput) as err:
        normalize_unit_sphere(cloud(points))
    assert (
        err.value.code
        == {"identical": "degenerate_points", "nan": "all_non_finite", "empty": "no_points"}[kind]
    )
