"""Occupancy providers by method name, and the tiled path of a method run.

A method can be tiled when it exposes its occupancy field: ``OCCUPANCY_PROVIDERS[name](params)``
returns ``provider(tile_cloud_in_unit_sphere) -> occupancy`` (see ``models.scene.tiling``).
Poisson, ball pivoting and alpha shapes build meshes directly and have no field, so they are
never tiled (``tiling=on`` with them is ``InvalidInput``). The network's field comes from
``models.nets.occupancy_method.network_field`` (imported on first use, so torch is only paid for
when a learned method is tiled).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

from models.baselines.implicit import hoppe_provider
from models.errors import InvalidInput, UnknownComponent
from models.methods import GridOptions, MethodOptions, MethodResult, MethodSpec, NetworkOptions, ProgressFn
from models.scene.tiling import OccupancyProvider, TilingConfig, plan_tiles, tiled_mesh
from models.structures import PointCloud


def _hoppe(params: GridOptions) -> OccupancyProvider:
    return hoppe_provider


def _network(params: NetworkOptions) -> OccupancyProvider:
    from models.nets.occupancy_method import InferenceConfig, get_networks, network_field, with_views

    loaded = get_networks(params.device)
    inference = with_views(InferenceConfig(), params)

    def provider(cloud: PointCloud):
        n = loaded.config.input_points
        return network_field(loaded.occupancy, cloud.points, n, params.seed, params.device, inference)

    return provider


def _network_level(params: NetworkOptions) -> float:
    from models.nets.occupancy_method import get_networks, iso_level

    return iso_level(get_networks(params.device))


#: method name -> (params -> occupancy provider)
OCCUPANCY_PROVIDERS: dict[str, Callable[[Any], OccupancyProvider]] = {
    "implicit-hoppe": _hoppe,
    "c2r3d-nocomplete": _network,
}

#: method name -> (params -> the occupancy level its surface sits at): the network's weights carry
#: the level they were calibrated for, and a tiled field cut at another level can have no surface;
#: methods not listed use ``TilingConfig.level``
OCCUPANCY_LEVELS: dict[str, Callable[[Any], float]] = {"c2r3d-nocomplete": _network_level}

#: occupancy queries per second, seconds to build one tile's provider and resident bytes a built
#: provider holds, per method, for the pre-flight estimate: measured by ``python -m
#: bench.scene_provider_rate`` (docs/benchmarks.md), the slower of its runs, so that the pre-flight
#: errs towards refusing. A network tile costs an encoding; each of its queries goes through the decoder.
QUERIES_PER_SECOND: dict[str, float | None] = {"implicit-hoppe": 30_000.0, "c2r3d-nocomplete": 850.0}
BUILD_SECONDS: dict[str, float] = {"implicit-hoppe": 0.2, "c2r3d-nocomplete": 15.6}
PROVIDER_BYTES: dict[str, int] = {"implicit-hoppe": 1024, "c2r3d-nocomplete": 2 * 1024**2}


def get_provider(name: str, params: MethodOptions) -> OccupancyProvider:
    """The occupancy provider of method ``name``; UnknownComponent for methods without a field."""
    if name not in OCCUPANCY_PROVIDERS:
        raise UnknownComponent("occupancy method (tiling)", name, list(OCCUPANCY_PROVIDERS))
    return OCCUPANCY_PROVIDERS[name](params)


def run_maybe_tiled(
    method: MethodSpec,
    unit: PointCloud,
    params: MethodOptions,
    tiling: TilingConfig,
    scale: float,
    progress: ProgressFn,
) -> tuple[MethodResult | None, dict]:
    """The tiled result of ``unit`` (points in the pipeline's unit sphere; ``scale`` = unit-sphere
    units per scan unit) when ``tiling`` asks for it, with ``report["sight"]`` as a method's when
    lines of sight were applied, else (None, report): the caller runs the method whole. The tiling
    report always says what was decided and why.
    """
    if tiling.mode == "off":
        return None, {"tiled": False, "reason": "tiling off"}
    if method.name not in OCCUPANCY_PROVIDERS or not isinstance(params, GridOptions):
        if tiling.mode == "on":
            raise InvalidInput(
                f"method {method.name!r} has no occupancy field and cannot be tiled; "
                f"use one of {', '.join(OCCUPANCY_PROVIDERS)}",
                code="invalid_option",
            )
        return None, {"tiled": False, "reason": f"method {method.name} has no occupancy field"}
    plan = plan_tiles(
        unit.points,
        params.resolution,
        tiling,
        units_per_scan_unit=scale,
        queries_per_second=QUERIES_PER_SECOND.get(method.name),
        build_seconds=BUILD_SECONDS.get(method.name, 0.0),
    )
    if plan.tiled and plan.tiles > tiling.max_tiles:
        raise InvalidInput(
            f"tiling would need {plan.tiles} tiles (limit {tiling.max_tiles}): coarsen the detail",
            code="too_large",
            details=plan.to_dict(),
        )
    if not plan.tiled:
        return None, {"tiled": False, "reason": plan.reason, "plan": plan.to_dict()}
    if method.name in OCCUPANCY_LEVELS:
        tiling = replace(tiling, level=OCCUPANCY_LEVELS[method.name](params))
    mesh, report = tiled_mesh(unit, get_provider(method.name, params), plan, tiling, progress, params.sight)
    report["tiled"] = True
    report["level"] = tiling.level
    report["reason"] = plan.reason
    report["cell_scan_units"] = plan.cell / scale
    carved = {"queries": report["queries"], "free_queries": report["free_queries"]}
    return MethodResult(mesh=mesh, report={"sight": carved} if params.sight is not None else {}), report
