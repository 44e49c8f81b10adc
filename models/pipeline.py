"""The per-object pipeline: one object's scan into a mesh, and how much to trust it.

``reconstruct_object(cloud, options, progress)`` runs, in order (each a stage name reported
through ``progress(stage, fraction)`` and timed in ``ReconstructionResult.timings``):

1. ``subsample``: keep at most ``options.max_points`` points (seeded uniform choice);
2. ``validate``: reject unusable input (``models.validate_geometry``), before and after
3. ``clean``: non-finite rows, duplicates, statistical outliers, optional crop box;
4. ``normalise``: centre and scale into the unit sphere, keeping the ``Transform``;
5. ``normals``: PCA normals when the method needs them and the scan has none (the learned methods
   do: their field is anchored to the oriented scan, ``models.nets.anchor``);
6. ``reconstruct``: the chosen method (a baseline or a network), in the unit sphere;
7. ``refine``: with ``options.refine == "observed"`` (``auto``, the default, means observed for a
   learned method), vertices near the scan move onto its local tangent planes
   (``models.postprocess.refine``; faces unchanged); nothing when ``off``;
8. ``denormalise``: back into the scan's own units and frame, float64 vertices, plus the cloud's
   georeferencing ``offset`` (so a LAS file's mesh lands at its true coordinates);
9. ``metrics``: mesh quality and input fidelity always; reference metrics when
   ``options.reference`` is given; for the learned methods ``inference`` (views, iso-level,
   network queries, the anchor and support-plane decisions).

Scenes and large assets are the outer layer: ``models.reconstruct.reconstruct`` is the entry
point, and with ``options.crop`` / ``options.roi`` or an active ``options.scene`` (clean-up
flags, mode ``largest`` | ``all``) it hands the scan to ``models.scene.run``, which runs the
stages ``region`` (on the whole cloud, before the subsample) and ``scene`` (floor/wall/outlier
removal, object separation), then this pipeline once per object; mode ``all`` returns the
objects in ``ReconstructionResult.objects``. This module imports nothing of the scene path.
``options.tiling`` replaces the method's single pass by tiles (occupancy methods only,
``models.scene.providers``) when the detail needs it.

Conventions, decided here once:

- the reference mesh is taken to be in the scan's units and in its true (georeferenced) frame,
  i.e. the same frame as ``ReconstructionResult.mesh``; no unit conversion is attempted;
- every metric is computed in the scan's local frame (true coordinates minus ``offset``) so that
  float64 georeferenced coordinates never lose precision in distance computations;
- input-fidelity taus are 0.5 %, 1 % and 2 % of the cleaned scan's bounding-box diagonal and,
  when the scan's units are known, 1 cm, 1.5 cm and 2 cm; all distances are in the scan's units;
- reference metrics follow Occupancy Networks (unit cube of the reference, taus 0.5/1/2 %) under
  ``reference``; for scans with known units the same comparison in real units (taus 1/1.5/2 cm)
  is under ``reference_metric``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Annotated, Any

import numpy as np

from models.errors import InvalidInput
from models.export.artifacts import ExportOptions
from models.export.frame import DEFAULT_FRAME, UpFrame
from models.methods import MethodOptions, MethodSpec, ProgressFn, no_progress
from models.metrics import compare_meshes, input_fidelity, mesh_quality
from models.metrics.compare import tau_key
from models.metrics.solidity import reference_solidity, solidity
from models.modes import AnchorMode, CompletionMode, OrientMode, RefineMode, SightMode
from models.options import CLI_ONLY, INTERNAL, Bounds, OptionField, check_options, check_value, option_fields
from models.postprocess.refine import RefineConfig
from models.preprocess import (
    CleanConfig,
    clean,
    normalize_unit_sphere,
    orient_consistently,
    orient_towards_viewpoints,
    pca_normals,
    validate_geometry,
)
from models.preprocess.clean import CleanReport
from models.preprocess.open_surface import OPEN_SURFACE_METHOD, open_surface_reason
from models.preprocess.sight import (
    SightLines,
    build_sight_lines,
    config_for,
    implausible_viewpoint,
    sight_report,
    usable_poses,
)
from models.preprocess.up import infer_up
from models.registry import (
    METHOD_OPTION_FIELDS,
    METHODS,
    get_method,
    ignored_options,
    method_options,
    missing_requirement,
)
from models.scene.config import SceneConfig
from models.scene.options import SceneOptions
from models.scene.region import Ball, Box
from models.scene.tiling import TilingConfig
from models.structures import METRES_PER_UNIT, Mesh, PointCloud, Transform

#: the method used when none is named: the learned grid prior, by the rule of docs/adr/0004
#: (it beat the watertight classical field on both the synthetic split and the real-mesh set);
#: ``implicit-hoppe`` needs no weights and no torch and is one option away
DEFAULT_METHOD = "grid-prior"
#: the method a thin-shell warning points to (ADR 0037)
SOLID_METHOD = "grid-prior-solid"

#: pipeline stages in the order ``reconstruct`` runs them (the names ``progress`` receives)
STAGES = (
    "subsample",
    "validate",
    "clean",
    "normalise",
    "normals",
    "reconstruct",
    "refine",
    "denormalise",
    "metrics",
)

#: input-fidelity tolerances relative to the scan's bounding-box diagonal: label -> share
RELATIVE_TAUS = {"0.5%diag": 0.005, "1%diag": 0.01, "2%diag": 0.02}

#: tolerances in metres for scans whose units are known: label -> metres
METRIC_TAUS = {"1cm": 0.01, "1.5cm": 0.015, "2cm": 0.02}

#: numpy's seed sequences take any non-negative integer; 32 bits is what every caller needs
MAX_SEED = 2**32 - 1


def method_option(name: str) -> Any:
    """A ``ReconstructOptions`` field for the method option ``name``, with the default of its one
    declaration (``models.registry.METHOD_OPTION_FIELDS``), where its help and bounds also live.
    """
    option = next(o for o in METHOD_OPTION_FIELDS if o.name == name)
    return field(default=option.default, metadata={"option": False, "method_option": True})


def available_methods() -> list[MethodSpec]:
    """Every registered method (``models.registry``), in listing order; none is imported."""
    return list(METHODS.values())


def unavailable_methods() -> list[dict]:
    """The registered methods that cannot run in this process: ``{"method", "reason"}`` each (torch
    or open3d missing, say), found without importing them. The CLI's ``methods`` and the
    service's ``GET /methods`` list them so that a missing method is never silent; running one is
    ``MethodUnavailable``.
    """
    out = []
    for spec in METHODS.values():
        reason = missing_requirement(spec)
        if reason is not None:
            out.append({"method": spec.name, "reason": reason})
    return out


@dataclass(frozen=True)
class ReconstructOptions:
    """Everything a caller may choose for one reconstruction (CLI flags and service form fields
    map onto these fields one to one).
    """

    method: str = DEFAULT_METHOD
    """a registered method's name (``c2r3d methods``, ``GET /methods``)"""
    resolution: int = method_option("resolution")
    completion: CompletionMode = method_option("completion")
    views: int | None = method_option("views")
    anchor: AnchorMode = method_option("anchor")
    unseen_bias: float | None = method_option("unseen_bias")
    close_gaps: int = method_option("close_gaps")
    max_points: Annotated[int, Bounds(ge=16)] | None = 200_000
    """use at most this many points of the scan (a seeded uniform subsample); unset: all"""
    clean: CleanConfig = field(default_factory=CleanConfig)
    """what cleaning removes"""
    seed: Annotated[int, Bounds(ge=0, le=MAX_SEED)] = 0
    """seed for every random choice (subsampling, metric sampling, methods)"""
    device: str = field(default="cpu", metadata=CLI_ONLY)
    """torch device for learned methods"""
    reference: Mesh | None = None
    """ground-truth mesh in the scan's units and true frame; enables reference metrics"""
    min_points: int = field(default=16, metadata=INTERNAL)
    """fewer usable points than this is ``InvalidInput(too_few_points)``"""
    normal_k: int = field(default=16, metadata=INTERNAL)
    """neighbours for PCA normals when the method needs normals and the scan has none"""
    orient: OrientMode = OrientMode.AUTO
    """how estimated normals are oriented: towards the scanners, outward, or auto (towards the
    scanners unless a pose is implausible; ``estimate_oriented_normals``)"""
    refine: RefineMode = RefineMode.AUTO
    """after the method, move vertices near the scan onto its local tangent planes
    (``models.postprocess.refine``; faces unchanged, so watertightness is kept); auto: observed for
    the learned methods, off for the classical ones (they already pass through the points)"""
    sight_lines: SightMode = SightMode.AUTO
    """where the scan has usable scanner poses, space a scanner looked through is outside for every
    occupancy method and clips ``poisson-hull`` (``models.preprocess.sight``); misses: also along a
    gridded scan's no-return directions far from every return; ``metrics.sight_lines`` says whether
    it was used and what it removed"""
    scene_sight: SightLines | None = None
    """lines of sight the caller built in the cloud's frame (offset removed) from more returns
    than the cloud holds: the scene layer builds them from the whole scan, floor and the other
    objects included, before it separates one object; None: built here from the cloud"""
    refine_config: RefineConfig = field(default_factory=RefineConfig)
    """how ``observed`` refinement moves the mesh (radius, passes, smoothing, unseen shells)"""
    metric_points: int = field(default=100_000, metadata=INTERNAL)
    """surface samples per mesh for reference metrics, and the most input points used for input
    fidelity (seeded subsample)"""
    crop: Box | None = None
    """keep only points inside this box (axis-aligned or oriented), in the scan's true frame and
    units; applied to the whole scan before anything else (``models.scene.region``)"""
    roi: Ball | None = None
    """keep only points within a radius of a point (true frame, scan units); with ``crop``, both"""
    scene: SceneConfig = field(default_factory=SceneConfig)
    """scene clean-up (floor, walls, outliers, far points) and mode single | largest | all
    (``models.scene.run``)"""
    tiling: TilingConfig = field(default_factory=TilingConfig)
    """tiled reconstruction of large objects for occupancy methods (``models.scene.tiling``)"""

    @property
    def needs_scene_layer(self) -> bool:
        """A region or scene clean-up is asked for: ``models.scene.run`` handles the scan."""
        return self.crop is not None or self.roi is not None or self.scene.active

    def __post_init__(self) -> None:
        # frozen: a mode given as a string is replaced by its member
        check_options(self)
        for option in METHOD_OPTION_FIELDS:
            object.__setattr__(self, option.name, check_value(option, getattr(self, option.name)))
        get_method(self.method)
        if self.max_points is not None and self.max_points < self.min_points:
            raise InvalidInput(
                f"max_points must be at least {self.min_points}, got {self.max_points}", code="invalid_option"
            )
        if self.metric_points < 1000:
            raise InvalidInput(
                f"metric_points must be >= 1000, got {self.metric_points}", code="invalid_option"
            )

    def method_options(self, sight: SightLines | None = None) -> MethodOptions:
        """The options of ``method`` (its ``MethodSpec.options``) from these, with the lines of
        sight ``sight``; ``InvalidInput`` for an option the method does not take.
        """
        return method_options(
            self.method, self._method_values(), seed=self.seed, device=self.device, sight=sight
        )

    def ignored_options(self) -> list[str]:
        """The method options set here that ``method`` does not take (``models.registry.ignored_options``)."""
        return ignored_options(self.method, self._method_values())

    def _method_values(self) -> dict[str, Any]:
        return {option.name: getattr(self, option.name) for option in METHOD_OPTION_FIELDS}


def _option_groups() -> dict[str, tuple[OptionField, ...]]:
    own = option_fields(ReconstructOptions)
    return {
        "Method": (*own[:1], *METHOD_OPTION_FIELDS),
        "Pipeline": own[1:],
        "Mesh export": option_fields(ExportOptions),
        "Scene": option_fields(SceneOptions),
    }


#: every option a caller gives one reconstruction, by group, in the order they are offered: the
#: method and its options, the pipeline's, the export's and the scene's; the CLI's flags (its help
#: panels) and the service's form fields are both generated from this table
OPTION_GROUPS: dict[str, tuple[OptionField, ...]] = _option_groups()


@dataclass(frozen=True)
class ReconstructionResult:
    """What ``reconstruct`` returns."""

    mesh: Mesh
    """vertices (V, 3) float64 in the scan's units and true frame (offset added back)"""
    metrics: dict
    """JSON-serialisable: method, units, input counts, clean report, mesh quality, input fidelity,
    reference metrics when a reference was given, timings"""
    completed: PointCloud | None
    """the completed cloud of methods with a completion stage, in the scan's frame; None here"""
    timings: dict
    """stage -> seconds, plus ``total``"""
    objects: tuple = ()
    """``models.scene.run.ObjectResult`` per object when ``options.scene.mode == "all"`` (then
    ``mesh`` is their union); empty otherwise"""
    up: UpFrame = DEFAULT_FRAME
    """the scan's up direction and its evidence (``models.preprocess.up``); the exports stand
    the mesh on it (``ExportOptions.up``)"""


def estimate_oriented_normals(cloud: PointCloud, k: int = 16, orient: str = "auto") -> tuple[PointCloud, str]:
    """Cloud with PCA normals over ``k`` neighbours, and a note saying how they were oriented.

    ``scanner``: towards the scanner positions (exact for genuine poses); ``outward``: the
    global propagation of ``models.preprocess.orient_consistently``; ``auto``: towards the
    scanners unless one of them lies inside the points' bounding box, then outward.

    Why ``auto`` distrusts a pose inside the bounding box: files often carry a pose that is no
    viewpoint at all, e.g. PCD's default ``VIEWPOINT 0 0 0`` written for a cloud sampled from CAD
    (``samples/4096_obj_06.pcd``, whose origin is the part's centre); trusting it turns every
    normal inward and Poisson builds the part inside out (IoU 0 against the CAD model). A
    tripod or hand-held scan of an industrial part is taken from outside it. Two rules were
    measured and rejected: "most scanner-oriented normals disagree with the outward ones" threw
    away genuine poses on one-sided scans of brackets, where the outward propagation is the one
    that is wrong, and hidden-point removal called most of a real Kinect view (``samples/milk.pcd``)
    invisible from its own sensor. A pose outside the box is also ignored when many of its returns
    lie behind nearer returns along the same ray (``models.preprocess.sight.implausible_viewpoint``:
    ``samples/bunnyInt32.e57``'s identity pose just below the bunny). Known limit: a scan taken from
    inside (a room) is oriented outward; pass ``scanner`` there.
    """
    if len(cloud) < 3:
        raise InvalidInput(f"{len(cloud)} points, at least 3 are needed for normals", code="too_few_points")
    normals = pca_normals(cloud.points, k)
    poses = cloud.scanner_positions
    has_poses = poses is not None and len(poses) > 0
    if orient == "scanner" and not has_poses:
        raise InvalidInput("orient='scanner' needs a scan with scanner positions", code="invalid_option")
    if has_poses and orient != "outward":
        lo, hi = cloud.points.min(axis=0), cloud.points.max(axis=0)
        inside = bool(((poses >= lo) & (poses <= hi)).all(axis=1).any())
        implausible = None if orient == "scanner" or inside else implausible_viewpoint(cloud)
        if orient == "scanner" or not (inside or implausible):
            towards = orient_towards_viewpoints(cloud.points, normals, np.asarray(poses), cloud.scan_index)
            return cloud.with_points(cloud.points, normals=towards), "estimated, towards the scanners"
        why = "a scanner pose inside the scan's bounding box" if inside else implausible
        note = f"estimated, outward ({why} was ignored)"
        return cloud.with_points(cloud.points, normals=orient_consistently(cloud.points, normals)), note
    outward = orient_consistently(cloud.points, normals)
    return cloud.with_points(cloud.points, normals=outward), "estimated, outward"


def _plain(value: Any) -> Any:
    """A mode as its string, anything else as it is (for the JSON metrics)."""
    return value.value if isinstance(value, StrEnum) else value


def _tau_table(points: np.ndarray, units: str) -> dict[str, float]:
    """Label -> tolerance in the scan's units (see ``RELATIVE_TAUS`` and ``METRIC_TAUS``)."""
    diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    taus = {label: share * diag for label, share in RELATIVE_TAUS.items()}
    if units != "unknown" and units in METRES_PER_UNIT:
        taus.update({label: m / METRES_PER_UNIT[units] for label, m in METRIC_TAUS.items()})
    return taus


def _input_fidelity(points: np.ndarray, mesh: Mesh, units: str, limit: int, seed: int) -> dict:
    if len(points) > limit:
        pick = np.sort(np.random.default_rng(seed).choice(len(points), limit, replace=False))
        points = points[pick]
    taus = _tau_table(points, units)
    raw = input_fidelity(points, mesh, tuple(taus.values()), normalise="none")
    out = {k: raw[k] for k in ("mean", "p95", "max", "points")}
    for label, tau in taus.items():
        out[f"share_within@{label}"] = raw[tau_key("share_within", tau)]
    out["taus"] = taus
    out["units"] = units
    return out


def reference_metrics(
    mesh: Mesh,
    reference: Mesh,
    offset: np.ndarray,
    units: str,
    options: ReconstructOptions,
    scanner_positions: np.ndarray | None = None,
    quality: dict | None = None,
) -> dict:
    """``{"reference": unit-cube metrics, "reference_solidity": volume ratio, genus error and
    seen/unseen completeness[, "reference_metric": metrics in real units]}`` of a mesh in the
    scan's local frame against ``reference`` in its true frame (``offset`` apart);
    ``scanner_positions`` in the local frame split completeness by what the scanners saw;
    ``quality``: the mesh's ``mesh_quality`` when the caller has it.
    """
    ref_local = replace(reference, vertices=np.asarray(reference.vertices, dtype=np.float64) - offset)
    n = options.metric_points
    out = {
        "reference": compare_meshes(
            mesh, ref_local, n_samples=n, seed=options.seed, normalise="unit_cube", iou_points=n
        ),
        "reference_solidity": reference_solidity(
            mesh, ref_local, scanner_positions, seed=options.seed, quality=quality
        ),
    }
    if units != "unknown" and units in METRES_PER_UNIT:
        taus = tuple(m / METRES_PER_UNIT[units] for m in METRIC_TAUS.values())
        metric = compare_meshes(
            mesh, ref_local, n_samples=n, taus=taus, seed=options.seed, normalise="none", iou_points=0
        )
        # relabel the per-tau keys from raw numbers in scan units to readable ones ("fscore@1cm")
        for label, tau in zip(METRIC_TAUS, taus, strict=True):
            for name in ("fscore", "precision", "recall"):
                metric[f"{name}@{label}"] = metric.pop(tau_key(name, tau))
        metric["units"] = units
        out["reference_metric"] = metric
    return out


def run_record(method: MethodSpec) -> dict:
    """What made this result: the c2r3d version, the UTC time, and the weights' SHA-256 for a
    method that ships weights (None for a classical one).
    """
    import datetime

    from models.versions import c2r3d_version

    weights = None
    if method.ready is not None:
        record = method.ready()
        if isinstance(record, dict) and "sha256" in record:
            weights = {"file": record.get("file"), "sha256": record["sha256"]}
    return {
        "c2r3d_version": c2r3d_version(),
        "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "weights": weights,
    }


def metrics_summary(metrics: dict) -> dict:
    """The short block at the top of metrics.json: watertight, genus, volume (scan units cubed),
    the observed share of the surface, reference scores when there is a reference, and every
    warning a user should read (thin shell, genus, an assumed up, a method chosen for them).
    """
    mesh, solid = metrics["mesh"], metrics["solidity"]
    warnings = [dict(w) for w in solid["warnings"]]
    if metrics["method"] != SOLID_METHOD:
        for warning in warnings:
            if warning["code"] == "thin_shell":
                warning["message"] += f"; --method {SOLID_METHOD} closes solid parts seen from one side"
    if metrics["up"].get("source") == "default":
        warnings.append(
            {
                "code": "up_assumed",
                "message": "nothing in the scan says which way is up: +Z was assumed (set --up if it opens on its side)",
            }
        )
    choice = metrics["method_choice"]
    if choice["used"] != choice["requested"]:
        warnings.append({"code": "method_chosen", "message": f"ran {choice['used']}: {choice['reason']}"})
    summary: dict = {
        "method": metrics["method"],
        "watertight": mesh["watertight"],
        "genus": mesh["genus"],
        "volume": solid["volume"],
        "units": metrics["units"],
        "shell_thickness_relative": solid["shell_thickness_relative"],
        "observed_surface_share": (metrics.get("provenance") or {}).get("observed_surface_share"),
        "up": metrics["up"].get("up_axis") or metrics["up"].get("up"),
        "up_source": metrics["up"].get("source"),
    }
    if "reference" in metrics:
        ref, solid_ref = metrics["reference"], metrics["reference_solidity"]
        summary["reference"] = {
            "iou": ref["iou"],
            "chamfer_l1": ref["chamfer_l1"],
            "fscore@0.01": ref.get("fscore@0.01"),
            "volume_ratio": solid_ref["volume_ratio"],
            "genus_error": solid_ref["genus_error"],
        }
    summary["warnings"] = warnings
    return summary


def choose_method(cloud: PointCloud, options: ReconstructOptions) -> tuple[ReconstructOptions, dict]:
    """The options a job runs with and ``metrics.method_choice`` (requested, used, why): the
    default method is a part prior, so an open 2.5-D scan (``open_surface_reason``) runs
    ``OPEN_SURFACE_METHOD`` instead; any other request runs as asked.
    """
    requested = options.method
    reason = open_surface_reason(cloud.points, cloud.units) if requested == DEFAULT_METHOD else None
    if reason is None or not _method_available(OPEN_SURFACE_METHOD):
        return options, {"requested": requested, "used": requested, "reason": "as requested"}
    chosen = replace(options, method=OPEN_SURFACE_METHOD)
    return chosen, {
        "requested": requested,
        "used": OPEN_SURFACE_METHOD,
        "reason": f"{reason}; {requested} is a prior of solid parts",
    }


def _method_available(name: str) -> bool:
    return any(spec.name == name for spec in available_methods())


def _local_scanner_positions(cloud: PointCloud) -> np.ndarray | None:
    """The scan's usable scanner positions in the local frame (the points' frame), or None when
    it has none that can be a viewpoint (``models.preprocess.sight.usable_poses``).
    """
    if cloud.scanner_positions is None or not usable_poses(cloud)[0]:
        return None
    return np.asarray(cloud.scanner_positions, dtype=np.float64)


def subsample(cloud: PointCloud, options: ReconstructOptions) -> PointCloud:
    """The pipeline's first stage: at most ``options.max_points`` points, a uniform choice seeded
    with ``options.seed`` (kept in their original order); the cloud itself when it is smaller.
    """
    if options.max_points is None or len(cloud) <= options.max_points:
        return cloud
    pick = np.random.default_rng(options.seed).choice(len(cloud), options.max_points, replace=False)
    return cloud.select(np.sort(pick))


def lines_of_sight(
    unit: PointCloud,
    mode: str,
    method: MethodSpec,
    given: SightLines | None = None,
    transform: Transform | None = None,
) -> tuple[SightLines | None, dict]:
    """The scanners' lines of sight of the normalised cloud (None with ``mode`` off, for a method
    that does not take them, or without usable poses) and the start of ``metrics.sight_lines``:
    used or why not, views, build seconds, and ``source`` (``scan``, or ``scene`` when ``given``,
    built by the caller in the cloud's frame, is moved into the unit frame by ``transform``).
    """
    if mode == "off":
        return None, sight_report(unit, None, mode)
    if not method.uses_sight_lines:
        return None, {"used": False, "reason": f"{method.name} does not take lines of sight"}
    t0 = time.perf_counter()
    sight: SightLines | None
    if given is not None and transform is not None:
        sight, source = given.transformed(transform.center, transform.scale), "scene"
    else:
        sight, source = build_sight_lines(unit, config_for(mode)), "scan"
    report = sight_report(unit, sight, mode)
    report["seconds"] = time.perf_counter() - t0
    if sight is not None:
        report["source"] = source
    return sight, report


def _sight_usage(usage: dict, scale: float, units: str) -> dict:
    """What the method's ``report["sight"]`` says the lines of sight did, volumes in the scan's units cubed."""
    out = {"applied": bool(usage), **usage}
    if "removed_volume" in out:
        out["removed_volume"] = float(out["removed_volume"]) / scale**3
        out["volume_units"] = f"{units}^3"
    return out


def resolved_refine(mode: str, method: MethodSpec) -> str:
    """The refine mode that runs: ``auto`` is ``observed`` for learned methods, ``off`` otherwise."""
    if mode != "auto":
        return mode
    return "observed" if method.learned else "off"


def refine_observed(mesh: Mesh, cloud: PointCloud, options: ReconstructOptions) -> tuple[Mesh, dict]:
    """``refine_to_observed`` with ``options.refine_config`` and the cloud's oriented normals
    (estimated here when it has none); radius = ``RefineConfig.radius`` x the cloud's diagonal, so
    the result does not depend on the frame (the pipeline calls it in the unit sphere).
    """
    from models.postprocess.refine import refine_to_observed

    with_normals, how = (
        (cloud, "from scan or method")
        if cloud.normals is not None
        else estimate_oriented_normals(cloud, k=options.normal_k, orient=options.orient)
    )
    config = options.refine_config
    pts = np.asarray(with_normals.points, np.float64)
    diagonal = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    refined, report = refine_to_observed(
        mesh, pts, np.asarray(with_normals.normals, np.float64), config.radius * diagonal, config
    )
    return refined, {"mode": "observed", "normals": how, "radius_share_of_diagonal": config.radius, **report}


class StageClock:
    """Per-stage wall seconds and progress events: ``begin(stage)`` reports 0, ``end(stage)``
    records the seconds since the previous ``end`` (or the start) and reports 1.
    """

    def __init__(self, progress: ProgressFn = no_progress):
        self.progress = progress
        self.timings: dict[str, float] = {}
        self.start = time.perf_counter()
        self._last = self.start

    def begin(self, stage: str) -> None:
        self.progress(stage, 0.0)

    def end(self, stage: str) -> None:
        now = time.perf_counter()
        self.timings[stage] = now - self._last
        self._last = now
        self.progress(stage, 1.0)


@dataclass(frozen=True)
class PreparedInput:
    """What the pipeline hands a method, and what it keeps to report on and undo afterwards."""

    input_points: int
    """points in the cloud as given"""
    cloud: PointCloud
    """the cloud after subsampling (scan frame and units)"""
    cleaned: PointCloud
    clean_report: CleanReport
    unit: PointCloud
    """the cleaned cloud in the unit sphere, with outward normals when the method needs them"""
    transform: Transform
    normals: str
    """where the normals came from: not needed | from scan | how they were estimated"""
    params: MethodOptions
    """the method's options (``MethodSpec.options``) from the caller's, with the lines of sight"""
    sight_lines: dict
    """the lines-of-sight report"""


def prepare_input(
    cloud: PointCloud,
    options: ReconstructOptions,
    method: MethodSpec,
    clock: StageClock | None = None,
) -> PreparedInput:
    """Cloud (scan frame and units) -> everything up to the method's call: subsample, validate,
    clean, normalise into the unit sphere, normals, lines of sight. Training data goes through
    this same function, so a learned method sees at training what it sees in service.
    """
    clock = clock or StageClock()
    n_input = len(cloud)
    clock.begin("subsample")
    cloud = subsample(cloud, options)
    clock.end("subsample")

    clock.begin("validate")
    validate_geometry(cloud.points, min_points=options.min_points)
    clock.end("validate")

    clock.begin("clean")
    cleaned, report = clean(cloud, options.clean)
    # cleaning can strip a marginal scan below the minimum or down to a plane: check again
    validate_geometry(cleaned.points, min_points=options.min_points)
    clock.end("clean")

    clock.begin("normalise")
    unit, transform = normalize_unit_sphere(cleaned)
    clock.end("normalise")

    clock.begin("normals")
    if not method.needs_normals:
        normals = "not needed"
    elif unit.normals is not None:
        normals = "from scan"
    else:
        unit, normals = estimate_oriented_normals(unit, k=options.normal_k, orient=options.orient)
    clock.end("normals")

    clock.begin("reconstruct")
    sight, sight_lines = lines_of_sight(
        unit, options.sight_lines, method, given=options.scene_sight, transform=transform
    )
    params = options.method_options(sight)
    return PreparedInput(n_input, cloud, cleaned, report, unit, transform, normals, params, sight_lines)


def reconstruct_object(
    cloud: PointCloud, options: ReconstructOptions = ReconstructOptions(), progress: ProgressFn = no_progress
) -> ReconstructionResult:
    """One object: cloud: points (N, 3) in the scan's frame and units (``offset`` removed) -> mesh
    in the same units and true frame, with metrics and per-stage timings (see the module
    docstring). ``options``' region and scene clean-up are the outer layer's
    (``models.reconstruct.reconstruct``, ``models.scene.run``) and are not applied here.

    Raises ``UnknownComponent`` for an unknown method, ``InvalidInput`` for unusable input,
    ``ReconstructionFailed`` when the method yields no surface, ``WeightsUnavailable`` for a
    learned method without weights.
    """
    if options.needs_scene_layer:
        raise ValueError(
            "a region or scene clean-up is the outer layer's: call models.reconstruct.reconstruct"
        )
    options, method_choice = choose_method(cloud, options)
    method = get_method(options.method)
    up = infer_up(cloud, options.scene.clean.up)
    clock = StageClock(progress)
    prepared = prepare_input(cloud, options, method, clock)
    unit, transform, params = prepared.unit, prepared.transform, prepared.params
    cloud, sight, sight_lines = prepared.cloud, params.sight, prepared.sight_lines
    timings, begin, end = clock.timings, clock.begin, clock.end
    seen = [0.0]

    def method_progress(stage: str, fraction: float) -> None:
        # methods report their own sub-stages, each from 0 to 1; the pipeline shows one
        # monotonic fraction for the whole "reconstruct" stage
        seen[0] = max(seen[0], min(max(float(fraction), 0.0), 1.0))
        progress("reconstruct", seen[0])

    from models.scene.providers import run_maybe_tiled

    tiled, tiling = run_maybe_tiled(method, unit, params, options.tiling, transform.scale, method_progress)
    result = tiled if tiled is not None else method.run(unit, params, method_progress)
    unit_mesh = result.mesh
    if sight is not None:
        sight_lines.update(_sight_usage(result.report.get("sight", {}), transform.scale, cloud.units))
    end("reconstruct")

    begin("refine")
    refine_mode = resolved_refine(options.refine, method)
    refine_report: dict = {"mode": refine_mode}
    if refine_mode == "observed":
        unit_mesh, refine_report = refine_observed(unit_mesh, unit, options)
        for key in ("mean_move", "max_move"):  # measured in the unit sphere; reported in the scan's units
            if key in refine_report:
                refine_report[key] = float(refine_report[key]) / transform.scale
                refine_report["length_units"] = cloud.units
    refine_report["requested"] = options.refine
    # every method's mesh says per vertex whether the scan saw it or the method inferred it,
    # measured on the final vertices (refinement moves them)
    from models.completion.provenance import annotate

    unit_mesh = annotate(unit_mesh, unit.points, scale=transform.scale)
    end("refine")

    begin("denormalise")
    # normals stay valid: the inverse is a translation and a positive uniform scale
    local = transform.inverse_mesh(unit_mesh, cloud.units)
    offset = np.asarray(cloud.offset, dtype=np.float64)
    mesh = replace(local, vertices=local.vertices + offset) if np.any(offset) else local
    end("denormalise")

    begin("metrics")
    points = prepared.cleaned.points.astype(np.float64)
    result_metrics: dict = {
        "method": method.name,
        "method_choice": method_choice,
        "resolution": options.resolution,
        "method_options": {o.name: _plain(getattr(params, o.name)) for o in option_fields(method.options)},
        "ignored_options": options.ignored_options(),
        "units": cloud.units,
        "offset": offset.tolist(),
        "input_points": prepared.input_points,
        "used_points": len(cloud),
        "normals": prepared.normals,
        "clean": prepared.clean_report.to_dict(),
        "tiling": tiling,
        "refine": refine_report,
        "sight_lines": sight_lines,
        "up": up.to_dict(),
        "mesh": mesh_quality(local),
        "input_fidelity": _input_fidelity(points, local, cloud.units, options.metric_points, options.seed),
    }
    result_metrics["solidity"] = solidity(local, cloud.units, result_metrics["mesh"], seed=options.seed)
    if options.reference is not None:
        positions = _local_scanner_positions(prepared.cleaned)
        result_metrics.update(
            reference_metrics(
                local, options.reference, offset, cloud.units, options, positions, result_metrics["mesh"]
            )
        )
    end("metrics")

    timings["total"] = time.perf_counter() - clock.start
    result_metrics["timings"] = dict(timings)
    # stage 1's completed cloud (scan frame) and the observed/inferred shares (models.completion)
    from models.completion.outputs import completion_outputs

    completed, extra = completion_outputs(result, local, transform, cloud)
    result_metrics.update(extra)
    # the method's own report, whole (learned methods: ``inference``); what the pipeline already
    # turned into its own entries (lines of sight, stage 1's completion) is not repeated
    for key, value in result.report.items():
        if key != "sight" and key not in result_metrics:
            result_metrics[key] = value
    result_metrics["run"] = run_record(method)
    result_metrics = {"summary": metrics_summary(result_metrics), **result_metrics}
    return ReconstructionResult(
        mesh=mesh, metrics=result_metrics, completed=completed, timings=timings, up=up
    )


__all__ = [
    "DEFAULT_METHOD",
    "STAGES",
    "ReconstructOptions",
    "ReconstructionResult",
    "available_methods",
    "choose_method",
    "estimate_oriented_normals",
    "get_method",
    "metrics_summary",
    "prepare_input",
    "reconstruct_object",
    "reference_metrics",
    "refine_observed",
    "subsample",
    "unavailable_methods",
]
