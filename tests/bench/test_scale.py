"""bench.scale.fit_slope: the log-log slope reported beside the scale plot."""

from __future__ import annotations

from bench.scale import fit_slope


def test_fit_slope_recovers_the_exponent_of_a_power_law():
    xs = [1e3, 1e4, 1e5, 1e6]
    assert abs(fit_slope(xs, [2e-6 * x**1.5 for x in xs]) - 1.5) < 1e-9


def test_fit_slope_ignores_missing_points_and_needs_two():
    assert fit_slope([1e3, 1e4], [None, 1.0]) is None
    assert abs(fit_slope([1e3, 1e4, 1e5], [1.0, None, 100.0]) - 1.0) < 1e-9
