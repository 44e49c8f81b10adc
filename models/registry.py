"""Every reconstruction method, declared once, imported only when it runs.

Each ``MethodSpec`` names its implementation as ``"module:function"`` (``LazyCallable``), so
listing, validating and describing methods (the CLI's ``methods``, the service's ``GET
/methods``, the pre-flight's ``check_method``) imports neither torch nor open3d. A method whose
module cannot be imported here is ``unavailable_methods`` (found without importing it) or, when
it is run, ``MethodUnavailable``.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping
from typing import Any

from models.errors import UnknownComponent
from models.methods import (
    GridOptions,
    GridPriorOptions,
    LazyCallable,
    LazyMesh,
    MethodOptions,
    MethodSpec,
    NetworkOptions,
    TwoStageOptions,
)
from models.options import OptionField, check_value, option_fields

_ABLATIONS = {
    "no_dc": "without the deformable convolution and its gate (FKAConv only)",
    "no_lsa": "without local self-attention",
    "no_ba": "without the boundary-aware modulation of the decoder",
}

_SPECS = (
    MethodSpec(
        name="poisson",
        run=LazyMesh("models.baselines.poisson:reconstruct_poisson"),
        description="screened Poisson (open3d), octree depth log2(resolution), low-density vertices trimmed",
        needs_normals=True,
        options=GridOptions,
    ),
    MethodSpec(
        name="poisson-hull",
        run=LazyCallable("models.baselines.poisson:reconstruct_poisson_hull"),
        description="screened Poisson clipped by the scanners' depth hull: faces in space a scanner "
        "saw empty are removed (needs scanner poses; plain poisson without them)",
        needs_normals=True,
        uses_sight_lines=True,
        options=GridOptions,
    ),
    MethodSpec(
        name="ball-pivoting",
        run=LazyMesh("models.baselines.ball_pivoting:reconstruct_ball_pivoting"),
        description="ball pivoting (open3d), radii 1.5/3/6 x point spacing; interpolates, leaves holes",
        needs_normals=True,
    ),
    MethodSpec(
        name="alpha",
        run=LazyMesh("models.baselines.alpha:reconstruct_alpha"),
        description="alpha shapes (open3d), smallest alpha of a ladder that closes the surface",
        needs_normals=False,
    ),
    MethodSpec(
        name="implicit-hoppe",
        run=LazyCallable("models.baselines.implicit:run_hoppe"),
        description="smoothed Hoppe signed distance from oriented points, coarse-to-fine marching cubes "
        "(the classical occupancy field behind tiled reconstruction)",
        needs_normals=True,
        uses_sight_lines=True,
        options=GridOptions,
    ),
    MethodSpec(
        name="c2r3d-nocomplete",
        run=LazyCallable("models.nets.occupancy_method:reconstruct_network"),
        description="C2R3D occupancy network (FKAConv-LSA-DC encoder, boundary-aware decoder) without "
        "the completion stage; coarse-to-fine marching cubes",
        needs_normals=True,  # the scan's field anchors the network's (models.nets.anchor)
        learned=True,
        uses_sight_lines=True,
        options=NetworkOptions,
    ),
    *(
        MethodSpec(
            name=f"ablation-{flag}",
            run=LazyCallable("models.nets.occupancy_method:reconstruct_ablation", flag=flag),
            description=f"ablation (paper Table 6): c2r3d-nocomplete {text}; for benchmarks",
            needs_normals=True,
            learned=True,
            uses_sight_lines=True,
            options=NetworkOptions,
        )
        for flag, text in _ABLATIONS.items()
    ),
    MethodSpec(
        name="grid-prior",
        run=LazyCallable("models.nets.grid_method:reconstruct_grid_prior"),
        description="learned grid prior: oriented points and lines of sight rasterised to a 3-D U-Net, "
        "trilinear features plus the scan's local Hoppe distance decoded by a small MLP",
        needs_normals=True,
        learned=True,
        uses_sight_lines=True,
        ready=LazyCallable("models.nets.weights:grid_prior_record"),
        options=GridPriorOptions,
    ),
    MethodSpec(
        name="grid-prior-solid",
        run=LazyCallable("models.nets.grid_method:reconstruct_grid_prior", release="solid"),
        description="grid prior trained on solid and thin-walled parts, with a behind-the-surface "
        "channel and a global code: closes solid parts seen from one side (ADR 0037; opt-in)",
        needs_normals=True,
        learned=True,
        uses_sight_lines=True,
        ready=LazyCallable("models.nets.weights:grid_prior_record", release="solid"),
        options=GridPriorOptions,
    ),
    MethodSpec(
        name="c2r3d",
        run=LazyCallable("models.completion.method:reconstruct_two_stage"),
        description="C2R3D two stages: PCN-style completion network (observed points kept, gaps filled; "
        "completion=auto|on|off) then the occupancy network; vertices flagged observed/inferred",
        needs_normals=True,
        learned=True,
        uses_sight_lines=True,
        options=TwoStageOptions,
    ),
    MethodSpec(
        name="c2r3d-adaptive",
        run=LazyCallable("models.completion.method:reconstruct_two_stage_adaptive"),
        description="c2r3d with adaptive completion density: the completed cloud has as many points as "
        "the part's estimated area needs at the scan's own spacing (2048-8192) instead of at most 3000",
        needs_normals=True,
        learned=True,
        uses_sight_lines=True,
        options=TwoStageOptions,
    ),
)

#: method name -> spec, in the order the CLI and ``GET /methods`` list them
METHODS: dict[str, MethodSpec] = {spec.name: spec for spec in _SPECS}

#: what a learned method's module needs beyond the package itself
LEARNED_REQUIRES = ("torch",)
#: what a classical method's module needs (open3d for the baselines that wrap it)
OPEN3D_METHODS = frozenset({"poisson", "poisson-hull", "ball-pivoting", "alpha"})


def requirements(spec: MethodSpec) -> tuple[str, ...]:
    """The third-party packages ``spec``'s implementation imports that may be missing here (the
    package's own modules always are; finding one of them would import its parent package).
    """
    needs = list(LEARNED_REQUIRES) if spec.learned else []
    if spec.name in OPEN3D_METHODS:
        needs.append("open3d")
    return tuple(needs)


def missing_requirement(spec: MethodSpec) -> str | None:
    """Why ``spec`` cannot run here (a module that cannot be found), or None; nothing is imported."""
    for module in requirements(spec):
        try:
            found = importlib.util.find_spec(module)
        except (ImportError, ValueError) as exc:
            return f"{module}: {exc}"
        if found is None:
            return f"{module} is not installed"
    return None


def get_method(name: str) -> MethodSpec:
    """The method registered as ``name``; ``UnknownComponent`` (listing the valid names) otherwise."""
    if name not in METHODS:
        raise UnknownComponent("method", name, list(METHODS))
    return METHODS[name]


def _method_option_fields() -> tuple[OptionField, ...]:
    seen: dict[str, OptionField] = {}
    for spec in _SPECS:
        for option in option_fields(spec.options):
            seen.setdefault(option.name, option)
    return tuple(seen.values())


#: every option some method takes, once each (a name several methods take has one declaration,
#: in the options class they share): the method flags of the CLI and fields of the service's form
METHOD_OPTION_FIELDS: tuple[OptionField, ...] = _method_option_fields()


def method_options(
    name: str, values: Mapping[str, Any], *, seed: int = 0, device: str = "cpu", sight=None
) -> MethodOptions:
    """The options of method ``name`` from ``values`` (keys of ``METHOD_OPTION_FIELDS``; missing
    keys: the defaults), with the pipeline's ``seed``, ``device`` and ``sight``. Each value is
    checked against its declaration (``InvalidInput(invalid_option)``); an option the method
    does not take is left out (``ignored_options`` names those given).
    """
    spec = get_method(name)
    taken = {option.name for option in option_fields(spec.options)}
    given = {
        option.name: check_value(option, values.get(option.name, option.default))
        for option in METHOD_OPTION_FIELDS
    }
    return spec.options(
        **{k: v for k, v in given.items() if k in taken}, seed=seed, device=device, sight=sight
    )


def ignored_options(name: str, values: Mapping[str, Any]) -> list[str]:
    """The method options in ``values`` set to something other than their default that method
    ``name`` does not take (``poisson`` has no test-time views): the pipeline reports them, so
    a caller never believes such an option was applied.
    """
    taken = {option.name for option in option_fields(get_method(name).options)}
    return [
        option.name
        for option in METHOD_OPTION_FIELDS
        if option.name not in taken and values.get(option.name, option.default) != option.default
    ]
