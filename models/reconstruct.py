"""The entry point of every reconstruction: a scan with a region or scene clean-up goes through
the scene layer (``models.scene.run``: region, floor and walls, objects, one reconstruction per
object), any other straight to the per-object pipeline (``models.pipeline.reconstruct_object``).
The CLI, the worker and the benches call ``reconstruct``; the per-object pipeline imports nothing
of the scene layer back (an import-linter contract).
"""

from __future__ import annotations

from models.methods import ProgressFn, no_progress
from models.pipeline import ReconstructionResult, ReconstructOptions, get_method, reconstruct_object
from models.scene.run import reconstruct_scene
from models.structures import PointCloud


def reconstruct(
    cloud: PointCloud, options: ReconstructOptions | None = None, progress: ProgressFn = no_progress
) -> ReconstructionResult:
    """cloud: points (N, 3) in the scan's frame and units (``offset`` removed) -> mesh in the same
    units and true frame, with metrics and per-stage timings (``models.pipeline``); ``options``
    None: the defaults.

    Raises ``UnknownComponent`` for an unknown method, ``InvalidInput`` for unusable input,
    ``ReconstructionFailed`` when the method yields no surface, ``WeightsUnavailable`` for a
    learned method without weights.
    """
    options = ReconstructOptions() if options is None else options
    get_method(options.method)
    if options.needs_scene_layer:
        return reconstruct_scene(cloud, options, progress)
    return reconstruct_object(cloud, options, progress)


__all__ = ["reconstruct"]
