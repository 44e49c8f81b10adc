"""The two-stage ``c2r3d`` method: complete the cloud, then the occupancy network meshes it.

``reconstruct_two_stage`` receives the pipeline's cleaned cloud in the unit sphere and

1. ``completion="off"``: skips stage 1; ``"on"``: always runs it; ``"auto"``: runs the network,
   and uses its output only when ``use_completion`` says so: the coverage estimate (share of the
   predicted complete surface within the scan's spacing of an observed point,
   ``models.completion.complete``) is below ``CompletionOptions.auto_coverage``, i.e. the scan
   misses a real part of the surface, and the noise estimate is below ``auto_noise``;
2. feeds the completed cloud (observed points after the outlier filter + inferred points, <= 3000
   for ``c2r3d``, an adaptive count for ``c2r3d-adaptive``) or the scan itself to the occupancy
   method ``c2r3d-nocomplete`` of ``models.nets.occupancy_method``;
3. annotates every mesh vertex with ``distance_to_scan`` (scan units) and ``observed``
   (``models.completion.provenance``), measured against the full observed scan.

It returns a ``MethodResult`` carrying the completed cloud (unit frame) and the ``completion``
report; ``completion_outputs`` turns them into ``ReconstructionResult.completed`` (scan frame)
and the metrics entry.

Completion weights load lazily, hash-checked, once per process and device (the one cache of
network state the style guide allows); ``WeightsUnavailable`` when missing or corrupt.
"""

from __future__ import annotations

import threading
from pathlib import Path

from models.checkpoints import DEFAULT_CHECKPOINT_DIR
from models.completion.complete import CompletionOptions, complete, use_completion
from models.completion.outputs import completion_outputs
from models.completion.provenance import annotate
from models.methods import MethodResult, ProgressFn, TwoStageOptions, no_progress
from models.nets.completion import CompletionNetwork, load_completion
from models.structures import PointCloud

#: merge and auto settings of the registered method ``c2r3d`` (3000 points at most)
DEFAULT_OPTIONS = CompletionOptions()
#: ``c2r3d-adaptive``: the same, with the output count following the part (``density="adaptive"``)
ADAPTIVE_OPTIONS = CompletionOptions(density="adaptive")

_CACHE: dict[tuple[str, str], tuple[CompletionNetwork, dict]] = {}
_LOCK = threading.Lock()


def get_completion_network(
    device: str = "cpu", checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR
) -> tuple[CompletionNetwork, dict]:
    """The hash-checked completion network and its record, loaded once per process and device."""
    key = (str(Path(checkpoint_dir).resolve()), str(device))
    with _LOCK:
        if key not in _CACHE:
            _CACHE[key] = load_completion(Path(checkpoint_dir), device)
        return _CACHE[key]


def clear_completion_cache() -> None:
    """Forget loaded completion networks (tests, or after new weights were written)."""
    with _LOCK:
        _CACHE.clear()


def reconstruct_two_stage(
    cloud: PointCloud,
    params: TwoStageOptions,
    progress: ProgressFn = no_progress,
    *,
    checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR,
    options: CompletionOptions = DEFAULT_OPTIONS,
) -> MethodResult:
    """Cloud in the unit sphere -> ``MethodResult`` in the same frame (see module docstring):
    ``completed`` the completed cloud (normals set, ``meta["observed"]`` (N,) bool) or None when
    completion did not run or was not used; ``report["completion"]``: {"mode", "ran", "used",
    "coverage_estimate", "auto_coverage", "noise_estimate", "auto_noise", "density",
    "target_points", "passes", "outliers_removed", "observed_points", "inferred_points",
    "seconds"}; ``report["inference"]`` as ``reconstruct_network``'s.
    """
    import time

    from models.nets.occupancy_method import reconstruct_network

    info: dict = {
        "mode": params.completion,
        "ran": False,
        "used": False,
        "auto_coverage": options.auto_coverage,
        "auto_noise": options.auto_noise,
        "density": options.density,
    }
    completed: PointCloud | None = None
    stage_input = cloud
    if params.completion != "off":
        t0 = time.perf_counter()
        progress("completion", 0.0)
        model, _ = get_completion_network(params.device, checkpoint_dir)
        result = complete(model, cloud.points, options, seed=params.seed, device=params.device)
        use = params.completion == "on" or use_completion(result, options)
        info.update(
            ran=True,
            used=bool(use),
            coverage_estimate=result.coverage,
            noise_estimate=result.noise,
            target_points=result.target,
            passes=result.passes,
            outliers_removed=result.outliers,
            observed_points=result.n_observed,
            inferred_points=result.n_inferred,
            seconds=time.perf_counter() - t0,
        )
        if use:
            completed = result.to_cloud(cloud)
            stage_input = PointCloud(
                points=result.points, normals=result.normals, units=cloud.units, meta=cloud.meta
            )
        progress("completion", 1.0)
    # the occupancy method (c2r3d-nocomplete) with the same checkpoint directory, anchored to the
    # scan itself (the completed cloud's inferred points were never seen)
    stage2 = reconstruct_network(stage_input, params, progress, checkpoint_dir=checkpoint_dir, observed=cloud)
    scale = float(cloud.meta.get("normalisation", {}).get("scale", 1.0))
    mesh = annotate(stage2.mesh, cloud.points, scale=scale)
    return MethodResult(mesh=mesh, completed=completed, report={**stage2.report, "completion": info})


def reconstruct_two_stage_adaptive(
    cloud: PointCloud, params: TwoStageOptions, progress: ProgressFn = no_progress, **kwargs
) -> MethodResult:
    """``c2r3d`` with ``ADAPTIVE_OPTIONS``: the completed cloud's size follows the part."""
    return reconstruct_two_stage(cloud, params, progress, **{"options": ADAPTIVE_OPTIONS, **kwargs})


__all__ = [
    "clear_completion_cache",
    "completion_outputs",
    "get_completion_network",
    "reconstruct_two_stage",
    "reconstruct_two_stage_adaptive",
]
