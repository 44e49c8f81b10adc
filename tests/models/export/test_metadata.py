import json
import math
from pathlib import Path

import numpy as np
import pytest

from models.errors import InvalidInput
from models.export import json_safe
from models.export.metadata import check_user_metadata, one_line_json


def test_json_safe_converts_numpy_paths_and_non_finite():
    out = json_safe(
        {"a": np.float32(1.5), "b": np.arange(3), "c": Path("/x"), "d": math.nan, "e": (1, np.int64(2))}
    )
    assert out == {"a": 1.5, "b": [0, 1, 2], "c": "/x", "d": None, "e": [1, 2]}
    json.dumps(out, allow_nan=False)


def test_json_safe_rejects_objects():
    with pytest.raises(InvalidInput) as err:
        json_safe({"x": object()})
    assert err.value.code == "invalid_option"


def test_check_user_metadata_refuses_reserved_keys():
    with pytest.raises(InvalidInput) as err:
        check_user_metadata({"lod": 1, "original_units": "mm", "source": "a"})
    assert err.value.details["reserved"] == ["lod", "original_units"]


def test_one_line_json_has_no_newlines_and_is_ascii():
    text = one_line_json({"note": "Maß\nzwei Zeilen"})
    assert "\n" not in text and text.isascii() and json.loads(text)["note"] == "Maß\nzwei Zeilen"
