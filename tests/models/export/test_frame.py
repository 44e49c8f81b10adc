"""The up rotation: maps the scan's up onto +Y, is a proper rotation, and undoes exactly."""

import numpy as np
import pytest

from models.errors import InvalidInput
from models.export.frame import AXES, UpFrame, axis_name, nearest_axis, parse_up, rotation_to_y_up


@pytest.mark.parametrize("name", list(AXES))
def test_each_axis_is_rotated_onto_plus_y_by_a_proper_rotation(name):
    rotation = rotation_to_y_up(AXES[name])
    assert np.array_equal(rotation @ np.asarray(AXES[name]), [0.0, 1.0, 0.0])
    assert np.allclose(rotation @ rotation.T, np.eye(3)) and np.isclose(np.linalg.det(rotation), 1.0)


def test_z_up_follows_the_usual_gltf_convention():
    # x stays, z becomes y, y becomes -z (Blender's glTF exporter, three.js examples)
    assert np.array_equal(rotation_to_y_up((0, 0, 1)), [[1, 0, 0], [0, 0, 1], [0, -1, 0]])


def test_a_tilted_up_vector_is_rotated_onto_plus_y():
    up = parse_up("1,2,3")
    assert np.allclose(rotation_to_y_up(up) @ np.asarray(up), [0.0, 1.0, 0.0])
    assert axis_name(up) is None and UpFrame(up).axis is None


def test_points_come_back_exactly_in_the_scan_frame():
    frame = UpFrame((0.0, -1.0, 0.0), "camera")
    points = np.random.default_rng(0).normal(size=(50, 3))
    viewer = points @ frame.to_y_up[:3, :3].T
    assert np.array_equal(frame.points_to_scan_frame(viewer), points)
    assert np.array_equal(frame.to_scan_frame @ frame.to_y_up, np.eye(4))
    assert UpFrame.from_dict(frame.to_dict()) == frame


@pytest.mark.parametrize("text,expected", [("+z", "+z"), ("Z", "+z"), ("-y", "-y"), ("0, 0, -5", "-z")])
def test_parse_up_takes_axis_names_and_vectors(text, expected):
    assert axis_name(parse_up(text)) == expected


@pytest.mark.parametrize("bad", ["up", "0,0", "0,0,0", "1,nan,0", ""])
def test_parse_up_refuses_what_is_no_direction(bad):
    with pytest.raises(InvalidInput) as err:
        parse_up(bad)
    assert err.value.code == "invalid_option"


def test_nearest_axis_snaps_only_within_the_angle():
    assert nearest_axis((0.05, 0.0, -1.0), 10.0) == "-z"
    assert nearest_axis((1.0, 1.0, 0.0), 10.0) is None


@pytest.mark.parametrize("bad", [[None, None], ["a", 1, 2], 5, [1.0, 2.0]])
def test_parse_up_refuses_non_numeric_sequences_with_a_typed_error(bad):
    with pytest.raises(InvalidInput):
        parse_up(bad)
