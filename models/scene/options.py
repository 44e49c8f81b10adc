"""The scene options as plain values (CLI flags, service form fields, a job row) ->
``ReconstructOptions`` fields ``crop``, ``roi``, ``scene``, ``tiling``.

One mapping for every caller: ``service/cli.py`` (``c2r3d reconstruct --crop ...``) and the
worker (``worker/runner.py``, from the options stored on a job) both call
``scene_options_from``, so the same values give the same reconstruction in both.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any

from models.errors import InvalidInput
from models.export.frame import parse_up
from models.modes import SceneMode, TilingMode
from models.options import Bounds, Vector, check_value, option_defaults, option_fields
from models.scene.cleanup import SceneCleanConfig
from models.scene.cluster import ClusterConfig
from models.scene.config import SceneConfig
from models.scene.region import Ball, Box
from models.scene.tiling import TilingConfig

#: any positive, finite distance (scan units)
_POSITIVE = Bounds(gt=0)


@dataclass(frozen=True, kw_only=True)
class SceneOptions:
    """The scene options as plain values, declared once (``models.options``): the CLI's flags, the
    service's form fields and a job row's keys; ``scene_options_from`` maps them to configs.
    """

    crop: Annotated[tuple[float, ...], Vector((6,))] | None = None
    """keep an axis-aligned box x0,y0,z0,x1,y1,z1 (true frame, scan units)"""
    crop_box: Annotated[tuple[float, ...], Vector((6, 7, 9))] | None = None
    """keep an oriented box cx,cy,cz,hx,hy,hz[,yaw[,pitch,roll]] (half sizes, degrees); not with crop"""
    roi: Annotated[tuple[float, ...], Vector((4,))] | None = None
    """keep a ball x,y,z,r (true frame, scan units)"""
    mode: SceneMode = SceneMode.SINGLE
    """single: one mesh of the scan; largest: the biggest object's; all: one mesh per object"""
    remove_floor: bool = False
    """drop the floor or table plane (RANSAC)"""
    remove_walls: bool = False
    """also drop large vertical planes (needs remove_floor)"""
    up: Annotated[tuple[float, ...], Vector((3,))] | None = None
    """the scan's up direction: an axis (+z, -y, ...) or a vector x,y,z; unset: from the floor, the
    format or the sensor frame (``models.preprocess.up``). Floor detection looks along it and the
    GLB/USD outputs stand it upright"""
    plane_threshold: Annotated[float, _POSITIVE] | None = None
    """floor and wall inlier distance (scan units; unset: 0.5 % of the scan's diagonal)"""
    max_range: Annotated[float, _POSITIVE] | None = None
    """drop points farther than this from the scanner (scan units)"""
    radius_outliers: Annotated[float, _POSITIVE] | None = None
    """drop points with fewer than 4 neighbours within this radius (scan units)"""
    statistical_outliers: Annotated[float, _POSITIVE] | None = None
    """drop statistical outliers beyond mean + this ratio x std of the neighbour distances"""
    gap: Annotated[float, _POSITIVE] | None = None
    """objects closer than this merge (scan units; unset: from the point spacing)"""
    min_object_points: Annotated[int, Bounds(ge=1)] = 200
    """objects with fewer points are debris"""
    min_object_size: Annotated[float, Bounds(ge=0)] = 0.0
    """objects smaller than this (scan units) are debris"""
    tiling: TilingMode = TilingMode.AUTO
    """tiled reconstruction of a large object (occupancy methods; auto: when the detail needs it)"""
    detail: Annotated[float, _POSITIVE] | None = None
    """target cell size in scan units (tiles when the resolution cannot reach it)"""
    tile_cells: Annotated[int, Bounds(ge=8)] = 64
    """lattice cells per tile edge (a multiple of 4)"""


#: every scene option -> its default (a missing key or None means the default)
SCENE_DEFAULTS: dict[str, object] = option_defaults(SceneOptions)

#: the vector options -> how many numbers each may have
VECTOR_COUNTS: dict[str, tuple[int, ...]] = {
    o.name: o.vector.counts for o in option_fields(SceneOptions) if o.vector is not None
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


def _xyz(numbers: list[float]) -> tuple[float, float, float]:
    return (numbers[0], numbers[1], numbers[2])


def scene_options_from(values: Mapping) -> dict:
    """Scene options (keys of ``SCENE_DEFAULTS``; other keys ignored, missing/None = default;
    vectors as ``"x,y,z"`` strings or number lists) -> ``{"crop": Box | None, "roi": Ball | None,
    "scene": SceneConfig, "tiling": TilingConfig}`` for ``ReconstructOptions(**...)``.

    ``crop`` is 6 corner numbers (x0, y0, z0, x1, y1, z1), ``crop_box`` is centre + half sizes
    [+ yaw [+ pitch, roll]] in degrees; giving both is ``InvalidInput(invalid_option)``, as is any
    value the configs refuse.
    """
    v: dict[str, Any] = {
        o.name: check_value(o, o.default if values.get(o.name) is None else values[o.name])
        if o.vector is None
        else values.get(o.name)
        for o in option_fields(SceneOptions)
    }
    vectors = {name: parse_vector(v[name], name) for name in VECTOR_COUNTS}
    if vectors["crop"] is not None and vectors["crop_box"] is not None:
        raise InvalidInput(
            "give crop or crop_box, not both", code="invalid_option", details={"field": "crop_box"}
        )
    box = None
    if vectors["crop"] is not None:
        corners = vectors["crop"]
        box = Box.from_corners(_xyz(corners[:3]), _xyz(corners[3:]))
    if vectors["crop_box"] is not None:
        oriented = vectors["crop_box"]
        box = Box.oriented(_xyz(oriented[:3]), _xyz(oriented[3:6]), *oriented[6:])
    ball = vectors["roi"]
    clean = SceneCleanConfig(
        max_range=v["max_range"],
        remove_floor=bool(v["remove_floor"]),
        remove_walls=bool(v["remove_walls"]),
        up=None if vectors["up"] is None else _xyz(vectors["up"]),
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
        "roi": None if ball is None else Ball(_xyz(ball[:3]), ball[3]),
        "scene": SceneConfig(mode=v["mode"], clean=clean, cluster=cluster),
        "tiling": TilingConfig(mode=v["tiling"], detail=v["detail"], tile_cells=int(v["tile_cells"])),
    }
