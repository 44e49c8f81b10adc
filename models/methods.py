"""The contract every reconstruction method fulfils, so that the pipeline can treat the learned
network and the classical baselines alike.

A method receives a cleaned cloud already normalised into the unit sphere (``points`` within
radius 1, centre at the origin; normals present when the method ``needs_normals``) and returns
a ``MethodResult`` in the same normalised frame: the mesh, stage 1's completed cloud where it has
one, and a report the pipeline puts into the metrics as it is. Loading, cleaning, normalising,
de-normalising, export and metrics are the pipeline's job, identical for every method, so
comparisons are fair. A classical surface function that returns a bare ``Mesh`` is registered
through ``LazyMesh``, which wraps it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Annotated, Protocol

from models.errors import MethodUnavailable
from models.modes import AnchorMode, CompletionMode, checked
from models.options import INTERNAL, Bounds, check_options, check_value, option_fields
from models.structures import Mesh, PointCloud

if TYPE_CHECKING:
    from models.preprocess.sight import SightLines

#: the most test-time views a learned method averages (each one decodes every query again)
MAX_VIEWS = 16


class ProgressFn(Protocol):
    """A progress callback: ``progress(stage, fraction)``, positional, as the pipeline calls it."""

    def __call__(self, stage: str, fraction: float, /) -> None:
        """stage: a pipeline stage name; fraction: 0..1 within that stage."""


def no_progress(stage: str, fraction: float) -> None:
    """The default progress callback: ignore."""


@dataclass(frozen=True, kw_only=True)
class MethodOptions:
    """What every method receives beside its cloud, and the base of each method's own options
    (``MethodSpec.options``): a subclass declares the options a caller may set for that method,
    typed, bounded and documented once (``models.options``); the pipeline fills the fields here.
    """

    seed: int = field(default=0, metadata=INTERNAL)
    """seed for every random choice the method makes (``ReconstructOptions.seed``)"""
    device: str = field(default="cpu", metadata=INTERNAL)
    """torch device for learned methods (``ReconstructOptions.device``)"""
    sight: SightLines | None = field(default=None, metadata=INTERNAL)
    """the scanners' lines of sight in the unit sphere (``models.preprocess.sight``), built by the
    pipeline where the scan has usable poses: occupancy methods force its free space outside and
    ``poisson-hull`` clips by it; methods say what it removed in ``MethodResult.report["sight"]``"""

    def __post_init__(self) -> None:
        check_options(self)


@dataclass(frozen=True, kw_only=True)
class GridOptions(MethodOptions):
    """Options of a method that meshes a grid: an occupancy field's marching cubes or Poisson's octree."""

    resolution: Annotated[int, Bounds(ge=16, le=512)] = 128
    """grid cells per axis for marching cubes, or the Poisson octree depth log2(resolution)"""


@dataclass(frozen=True, kw_only=True)
class GridPriorOptions(GridOptions):
    """Options of the grid prior's releases (``grid-prior``, ``grid-prior-solid``)."""

    unseen_bias: Annotated[float, Bounds(ge=-4.0, le=4.0)] | None = None
    """how readily the prior closes space no scan point is near: a logit taken off its occupancy
    three grid cells and more from every point (ramped in from one cell); above 0 it closes less
    (open containers, thin sheets), below 0 more; unset: the release's value, chosen on the
    validation split (``bench.unseen_bias``)"""
    close_gaps: Annotated[int, Bounds(ge=0, le=9)] = 5
    """close gaps and tunnels up to this many meshing-grid cells wide before the surface is
    extracted (a grey-scale closing of the occupancy field; the default chosen on the validation
    split, ``bench.close_gaps``, ADR 0039); 0: the field as the network gives it"""


@dataclass(frozen=True, kw_only=True)
class NetworkOptions(GridOptions):
    """Options of the occupancy networks (``c2r3d-nocomplete`` and its ablations)."""

    views: Annotated[int, Bounds(ge=1, le=MAX_VIEWS)] | None = None
    """test-time views averaged, each one decoding every query again; unset: the method's own
    default (``models.nets.occupancy_method.InferenceConfig.views``)"""
    anchor: AnchorMode = AnchorMode.AUTO
    """the scan's own field where the scan saw the surface, the network's elsewhere
    (``models.nets.anchor``; auto: unless the scan's noise estimate says it is noisy), and, with auto
    and on, a cut at the base a standing part stood on (``models.nets.support``); off: the network
    alone"""


@dataclass(frozen=True, kw_only=True)
class TwoStageOptions(NetworkOptions):
    """Options of the two-stage methods (``c2r3d``, ``c2r3d-adaptive``): the network's and completion."""

    completion: CompletionMode = CompletionMode.AUTO
    """whether the completion network fills the scan's gaps first (auto: where the scan's
    coverage estimate says it is partial)"""


def check_views(views: int | None) -> None:
    """``InvalidInput(invalid_option)`` unless ``views`` is None or an integer in [1, MAX_VIEWS]."""
    check_value(_VIEWS, views)


def check_anchor(mode: str) -> None:
    """``InvalidInput(invalid_option)`` unless ``mode`` is an ``AnchorMode``."""
    checked(AnchorMode, mode, "anchor")


_VIEWS = next(f for f in option_fields(NetworkOptions) if f.name == "views")


class LazyCallable:
    """A callable named by ``"package.module:attribute"`` (with keyword arguments bound), imported
    on its first call: the registry lists every method without importing torch or open3d, so an
    API process that only validates and queues never loads them. An import that fails is
    ``MethodUnavailable`` naming the module and the reason.
    """

    def __init__(self, target: str, **bound):
        module, _, attribute = target.partition(":")
        if not module or not attribute:
            raise ValueError(f"a lazy target is 'module:attribute', got {target!r}")
        self.target, self.module, self.attribute, self.bound = target, module, attribute, bound
        self._resolved: Callable | None = None

    def resolve(self) -> Callable:
        """The named callable, imported on first use (with the bound keywords applied);
        ``MethodUnavailable`` when its module cannot be imported.
        """
        if self._resolved is None:
            import importlib

            try:
                function = getattr(importlib.import_module(self.module), self.attribute)
            except ImportError as exc:
                raise MethodUnavailable(
                    f"{self.module} cannot be imported ({type(exc).__name__}: {exc})",
                    details={"module": self.module},
                ) from exc
            self._resolved = partial(function, **self.bound) if self.bound else function
        return self._resolved

    def __call__(self, *args, **kwargs):
        """Call the resolved callable with these arguments."""
        return self.resolve()(*args, **kwargs)

    def __repr__(self) -> str:
        bound = "".join(f", {k}={v!r}" for k, v in self.bound.items())
        return f"LazyCallable({self.target!r}{bound})"


@dataclass(frozen=True)
class MethodResult:
    """What a method returns, in the unit sphere's frame.

    mesh: the watertight mesh; ``vertex_attributes`` it owns (e.g. ``distance_to_scan``)
    completed: stage 1's completed cloud (normals set, ``meta["observed"]`` (N,) bool), or None
    report: metrics entries, each a JSON-able dict, copied whole into the job's metrics:
        ``inference`` (a learned field: views, queries, anchor, support), ``completion`` (stage 1:
        mode, ran, used, coverage, ...), ``sight`` (what the lines of sight removed: queries,
        free_queries, removed_volume (unit sphere) or removed_face_share; the pipeline reports it
        under ``sight_lines`` in the scan's units)
    """

    mesh: Mesh
    completed: PointCloud | None = None
    report: dict = field(default_factory=dict)


class LazyMesh(LazyCallable):
    """A ``LazyCallable`` for a surface function that returns a bare ``Mesh`` (the classical
    baselines): called, it returns ``MethodResult(mesh)``.
    """

    def __call__(self, *args, **kwargs) -> MethodResult:
        """The surface function's mesh, as a ``MethodResult`` with no completed cloud and no
        report.
        """
        return MethodResult(mesh=self.resolve()(*args, **kwargs))


@dataclass(frozen=True)
class MethodSpec:
    """A registered reconstruction method."""

    name: str
    run: Callable[..., MethodResult]
    """(cloud in unit sphere, options: an instance of ``options``, progress) -> ``MethodResult``
    in the unit sphere's frame"""
    description: str
    options: type[MethodOptions] = MethodOptions
    """the options this method takes (``MethodOptions`` or a subclass); the CLI's flags, the
    service's form and ``GET /methods`` are generated from it"""
    needs_normals: bool = False
    """the pipeline estimates normals first when the scan has none"""
    learned: bool = False
    """uses network weights (readiness checks them)"""
    uses_sight_lines: bool = False
    """takes ``MethodOptions.sight``: an occupancy field it keeps empty where a scanner looked
    through, or a mesh it clips there"""
    ready: Callable[[], object] | None = None
    """checks what the method needs to run (its weights: present and matching their SHA-256) or
    raises ``WeightsUnavailable``, without importing the method; the service's readiness check
    calls it for the default method"""
