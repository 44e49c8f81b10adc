"""Metadata that travels inside the exported files.

One JSON-safe dict per file: the caller's metadata (source, metrics, method, model version,
...) plus the exporter's own facts under reserved keys (units, frame, LOD level, what post-
processing did). The caller may not set reserved keys: a file must never claim units it was
not written in.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from models.errors import InvalidInput

#: keys the exporter writes itself
RESERVED_KEYS: frozenset[str] = frozenset(
    {
        "units",
        "original_units",
        "scale_to_metres",
        "frame",
        "center_offset",
        "lod",
        "postprocess",
    }
)

#: default ``generator`` entry; the caller's own ``generator`` key wins
GENERATOR = "c2r3d"


def json_safe(value):
    """``value`` with numpy scalars/arrays as Python numbers/lists, paths as str, NaN/inf as None."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, str | int | bool) or value is None:
        return value
    if isinstance(value, Path):
        return str(value)
    raise InvalidInput(
        f"metadata value of type {type(value).__name__} is not JSON-serialisable", code="invalid_option"
    )


def check_user_metadata(metadata: dict | None) -> dict:
    """The caller's metadata, JSON-safe; raises InvalidInput(code="invalid_option") on reserved keys."""
    metadata = dict(metadata or {})
    clash = sorted(RESERVED_KEYS & set(metadata))
    if clash:
        raise InvalidInput(
            f"metadata keys {clash} are set by the exporter",
            code="invalid_option",
            details={"reserved": clash},
        )
    safe = json_safe(metadata)
    json.dumps(safe)  # raises early rather than inside a writer
    return safe


def one_line_json(metadata: dict) -> str:
    """Compact ASCII JSON without newlines, for PLY/OBJ header comments."""
    return json.dumps(metadata, ensure_ascii=True, separators=(",", ":"), sort_keys=True)
