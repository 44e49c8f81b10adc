"""Options declared once (``models.options``): fields read with their docstrings, bounds and
modes, and checked the same way for every caller.
"""

from dataclasses import dataclass, field
from typing import Annotated

import pytest

from models.errors import InvalidInput
from models.export.artifacts import ExportOptions
from models.modes import AnchorMode
from models.options import INTERNAL, Bounds, Vector, check_options, option_defaults, option_fields
from models.pipeline import ReconstructOptions
from models.registry import METHOD_OPTION_FIELDS, METHODS, ignored_options, method_options
from models.scene.options import SCENE_DEFAULTS, VECTOR_COUNTS


@dataclass(frozen=True)
class _Example:
    size: Annotated[int, Bounds(ge=1, le=9)] = 3
    """how big"""
    mode: AnchorMode = AnchorMode.AUTO
    """which way"""
    box: Annotated[tuple[float, ...], Vector((6,))] | None = None
    """a box"""
    hidden: int = field(default=0, metadata=INTERNAL)
    """not an option"""

    def __post_init__(self) -> None:
        check_options(self)


def test_option_fields_read_type_default_bounds_and_the_docstring_under_each_field():
    size, mode, box = option_fields(_Example)
    assert (size.name, size.kind, size.default, size.help) == ("size", int, 3, "how big")
    assert size.bounds == Bounds(ge=1, le=9) and size.describe() == "how big (1-9)"
    assert mode.choices == ("auto", "on", "off") and mode.describe() == "which way (auto | on | off)"
    assert box.kind is tuple and box.nullable and box.vector == Vector((6,))
    assert option_defaults(_Example) == {"size": 3, "mode": AnchorMode.AUTO, "box": None}


def test_check_options_turns_a_mode_string_into_its_member_and_refuses_out_of_bounds_values():
    assert _Example(mode="off").mode is AnchorMode.OFF
    for bad, message in (({"size": 0}, r"size must be in \[1, 9\]"), ({"size": 2.5}, "size must be an integer"),
                         ({"size": True}, "integer"), ({"mode": "sometimes"}, "mode must be one of")):  # fmt: skip
        with pytest.raises(InvalidInput, match=message) as err:
            _Example(**bad)
        assert err.value.code == "invalid_option"


def test_an_option_without_a_docstring_is_a_declaration_error():
    @dataclass(frozen=True)
    class Undocumented:
        size: int = 3

    with pytest.raises(TypeError, match="no docstring"):
        option_fields(Undocumented)


def test_every_method_option_has_one_declaration_and_reconstruct_options_carries_its_default():
    names = [o.name for o in METHOD_OPTION_FIELDS]
    assert names == ["resolution", "views", "anchor", "unseen_bias", "close_gaps", "completion"]
    defaults = ReconstructOptions()
    for option in METHOD_OPTION_FIELDS:
        assert getattr(defaults, option.name) == option.default
    assert next(o for o in METHOD_OPTION_FIELDS if o.name == "resolution").bounds == Bounds(ge=16, le=512)


def test_each_method_is_called_with_its_own_options_class():
    assert type(method_options("alpha", {})).__name__ == "MethodOptions"
    assert not hasattr(method_options("poisson", {"resolution": 64}), "views")
    two_stage = method_options("c2r3d", {"resolution": 64, "views": 2, "completion": "on"}, seed=7)
    assert (two_stage.resolution, two_stage.views, two_stage.completion, two_stage.seed) == (64, 2, "on", 7)
    assert all(isinstance(method_options(name, {}), spec.options) for name, spec in METHODS.items())


def test_an_option_the_method_does_not_take_is_named_not_applied():
    assert ignored_options("poisson", {"views": 4, "completion": "auto", "resolution": 64}) == ["views"]
    assert ReconstructOptions(method="alpha", resolution=64).ignored_options() == ["resolution"]
    assert ReconstructOptions(method="c2r3d", views=2).ignored_options() == []


def test_one_resolution_range_for_the_library_and_bounds_checked_on_export_options():
    for resolution in (8, 1024):
        with pytest.raises(InvalidInput, match=r"resolution must be in \[16, 512\]"):
            ReconstructOptions(resolution=resolution)
    with pytest.raises(InvalidInput, match="smooth"):
        ExportOptions(smooth=1000)


def test_the_scene_table_is_the_scene_options_declaration():
    assert SCENE_DEFAULTS["mode"] == "single" and SCENE_DEFAULTS["tile_cells"] == 64
    assert VECTOR_COUNTS == {"crop": (6,), "crop_box": (6, 7, 9), "roi": (4,), "up": (3,)}
