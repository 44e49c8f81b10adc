from dataclasses import replace

import numpy as np

from models.export import scale_to_metres
from models.export.units import float32_origin
from models.structures import Mesh


def _mesh(units: str) -> Mesh:
    v = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    return Mesh(
        v,
        np.array([[0, 1, 2]]),
        units=units,
        vertex_attributes={"distance_to_scan": np.ones(3), "provenance": np.ones(3)},
    )


def test_scale_to_metres_scales_geometry_and_length_attributes_only():
    out, factor = scale_to_metres(_mesh("mm"))
    assert factor == 1e-3 and out.units == "m"
    assert np.array_equal(out.vertices, _mesh("mm").vertices * 1e-3)
    assert np.array_equal(out.vertex_attributes["distance_to_scan"], np.full(3, 1e-3))
    assert np.array_equal(out.vertex_attributes["provenance"], np.ones(3))


def test_scale_to_metres_inches_and_us_survey_feet():
    assert scale_to_metres(_mesh("in"))[1] == 0.0254
    assert scale_to_metres(_mesh("us-ft"))[1] == 1200.0 / 3937.0


def test_scale_to_metres_metres_and_unknown_are_unchanged():
    for units in ("m", "unknown"):
        m = _mesh(units)
        out, factor = scale_to_metres(m)
        assert factor == 1.0 and out is m


def test_float32_origin_zero_near_origin_and_centre_far_away():
    m = _mesh("m")
    assert np.array_equal(float32_origin(m.vertices), np.zeros(3))
    far = replace(m, vertices=m.vertices + 1e6)
    assert np.allclose(float32_origin(far.vertices), [1e6 + 5, 1e6 + 5, 1e6])
