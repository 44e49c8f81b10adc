"""The scene options as plain values (CLI flags, service form fields, a job row) ->
``ReconstructOptions`` fields ``crop``, ``roi``, ``scene``, ``tiling``.

One mapping for every caller: ``service/cli.py`` (``c2r3d reconstruct --crop ...``) and the
worker (``worker/runner.py``, from the options stored on a job) both call
``scene_options_from``, so the same values give the same reconstruction in both.
"""

from __future__ import annotations

from collections.abc import Mapping

from models.errors import InvalidInput
from models.export.frame import parse_up
from models.scene.cleanup import SceneCleanConfig
from models.scene.cluster import ClusterConfig
from models.scene.config import SceneConfig
from models.scene.region import Ball, Box
from models.scene.tiling import TilingConfig

#: every scene option -> its default (a missing key or None means the default)
SCENE_DEFAULTS: dict[str, object] = {
    "crop": None,
    "crop_box": None,
    "roi": None,
    "mode": "single",
    "remove_floor": False,
    "remove_walls": False,
    "up": None,
    "plane_threshold": None,
    "max_range": None,
    "radius_outliers": None,
    "statistical_outliers": None,
    "gap": None,
    "min_object_points": 200,
    "min_object_size": 0.0,
    "tiling": "auto",
    "detail": None,
    "tile_cells": 64,
}

#: the vector options -> how many numbers each may have
VECTOR_COUNTS: dict[str, tuple[int, ...]] = {
    "crop": (6,),
    "crop_box": (6, 7, 9),
    "roi": (4,),
    "up": (3,),
}


def parse_numbers(value, counts: tuple[int, ...], name: str) -> list[float] | None:
    """``"1,2,3"`` or ``[1, 2, 3]`` -> ``[1.0, 2.0, 3.0]`` with one of ``counts`` values;
    None/blank -> None; ``InvalidInput(invalid_option)`` naming ``name`` otherwise.
    """
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    try:
        parts = value.split(",") if isinstance(value, str) else list(value)
        numbers = [float(v) for v in parts]
    except (TypeError, ValueError):
        numbers = []
    if len(numbers) not in counts:
        raise InvalidInput(
            f"{name} takes {' or '.join(map(str, counts))} comma-separated numbers, got {value!r}",
            code="invalid_option",
            details={"field": name},
        )
    return numbers


def parse_vector(value, name: str) -> list[float] | None:
    """A vector option (a key of ``VECTOR_COUNTS``) as numbers; ``up`` also takes an axis name
    (``+z``, ``-y``, ...; ``models.export.frame.parse_up``) and comes back as a unit vector.
    """
    if name == "up" and value is not None and not (isinstance(value, str) and not value.strip()):
        return list(parse_up(value))
    return parse_numbers(value, VECTOR_COUNTS[name], name)


def scene_options_from(values: Mapping) -> dict:
    """Scene options (keys of ``SCENE_DEFAULTS``; other keys ignored, missing/None = default;
    vectors as ``"x,y,z"`` strings or number lists) -> ``{"crop": Box | None, "roi": Ball | None,
    "scene": SceneConfig, "tiling": TilingConfig}`` for ``ReconstructOptions(**...)``.

    ``crop`` is 6 corner numbers (x0, y0, z0, x1, y1, z1), ``crop_box`` is centre + half sizes
    [+ yaw [+ pitch, roll]] in degrees; giving both is ``InvalidInput(invalid_option)``, as is any
    value the configs refuse.
    """
    v = {k: (SCENE_DEFAULTS[k] if values.get(k) is None else values[k]) for k in SCENE_DEFAULTS}
    vectors = {name: parse_vector(v[name], name) for name in VECTOR_COUNTS}
    if vectors["crop"] is not None and vectors["crop_box"] is not None:
        raise InvalidInput(
            "give crop or crop_box, not both", code="invalid_option", details={"field": "crop_box"}
        )
    box = None
    if vectors["crop"] is not None:
        corners = vectors["crop"]
        box = Box.from_corners(tuple(corners[:3]), tuple(corners[3:]))
    if vectors["crop_box"] is not None:
        oriented = vectors["crop_box"]
        box = Box.oriented(tuple(oriented[:3]), tuple(oriented[3:6]), *oriented[6:])
    ball = vectors["roi"]
    clean = SceneCleanConfig(
        max_range=v["max_range"],
        remove_floor=bool(v["remove_floor"]),
        remove_walls=bool(v["remove_walls"]),
        up=None if vectors["up"] is None else tuple(vectors["up"]),
        plane_threshold=v["plane_threshold"],
        radius=v["radius_outliers"],
        statistical_std_ratio=v["statistical_outliers"],
    )
    cluster = ClusterConfig(
        gap=v["gap"],
        min_object_points=int(v["min_object_points"]),
        min_object_size=float(v["min_object_size"]),
    )
    return {
        "crop": box,
        "roi": None if ball is None else Ball(tuple(ball[:3]), ball[3]),
        "scene": SceneConfig(mode=v["mode"], clean=clean, cluster=cluster),
        "tiling": TilingConfig(mode=v["tiling"], detail=v["detail"], tile_cells=int(v["tile_cells"])),
    }
