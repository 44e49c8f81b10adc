"""Complete a raw partial scan in its own frame: what a training data loader can feed the
occupancy network instead of the partial scan (to fine-tune it on completion outputs).

``complete_scan(model, points)`` repeats what ``c2r3d`` does before the occupancy network, in the
same order: the pipeline's default ``clean``, ``normalize_unit_sphere``, ``complete`` (outlier
filter, network, merge with the observed points kept), then the inverse transform, so the
completed cloud comes back in the caller's frame and units (normals are unchanged by the
transform: its scale is positive).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float

from models.completion.complete import Completion, CompletionOptions, complete
from models.nets.completion import CompletionNetwork
from models.preprocess import CleanConfig, clean, normalize_unit_sphere
from models.structures import PointCloud

#: the options of ``c2r3d`` (at most 3000 points)
DEFAULT_OPTIONS = CompletionOptions()


def complete_scan(
    model: CompletionNetwork,
    points: Float[np.ndarray, "N 3"],
    options: CompletionOptions = DEFAULT_OPTIONS,
    seed: int = 0,
    device: str = "cpu",
) -> Completion:
    """points: (N, 3) a partial scan in any frame and units (no floor returns) -> its ``Completion``
    in the same frame: ``points`` (M, 3) float32 observed first then inferred, ``observed`` (M,)
    flags, ``normals``, ``predicted`` and ``gap`` in the input's units; ``coverage`` and
    ``noise`` as measured in the unit sphere. Raises ``InvalidInput`` for an empty or degenerate
    scan (``normalize_unit_sphere``).
    """
    cloud, _ = clean(PointCloud(points=np.asarray(points, dtype=np.float32)), CleanConfig())
    unit, transform = normalize_unit_sphere(cloud)
    result = complete(model, unit.points, options, seed=seed, device=device)
    return dataclasses.replace(
        result,
        points=transform.inverse_points(result.points).astype(np.float32),
        predicted=transform.inverse_points(result.predicted).astype(np.float32),
        gap=result.gap / transform.scale,
    )


__all__ = ["complete_scan"]
