"""Inference of the completion network: observed points kept, predicted points fill the gaps.

``complete(model, points, options, seed)`` on a cloud in the unit sphere:

1. the input is resampled to the network's ``input_points`` (FPS; repeats when fewer) and the
   network predicts a complete cloud of ``n_fine`` points in the same frame;
2. **merge**: the output keeps the distinct resampled input points exactly (flag *observed*) and
   adds the predicted points farther than ``gap`` from every observed point (flag *inferred*),
   where ``gap = gap_factor x`` the median nearest-neighbour spacing of the observed points
   (a predicted point closer than the scan's own spacing is already represented by the scan).
   When there are more inferred points than ``n_output - n_observed``, FPS picks them so they
   stay evenly spread;
3. **coverage estimate**: the share of the predicted complete surface that lies within ``gap``
   of the scan (1 - inferred share before the cap). The network's prediction stands in for the
   unknown complete part; ``completion=auto`` skips completion when this is at least
   ``auto_coverage`` (value chosen from bench/completion.py on the test split, see
   docs/completion.md);
4. unit normals of the merged cloud by ``models.preprocess.estimate_normals`` (PCA over
   ``normal_k`` neighbours, oriented outward by its global strategy: no scanner position applies
   to inferred points).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from jaxtyping import Float

from models.nets.completion import CompletionNetwork
from models.ops.knn import knn
from models.preprocess import estimate_normals, farthest_point_sample
from models.structures import PointCloud


@dataclass(frozen=True)
class CompletionOptions:
    """How a completion is merged and judged."""

    n_output: int = 3000
    """most points in the completed cloud (observed + inferred)"""
    gap_factor: float = 1.5
    """a predicted point counts as covered when closer than this x the scan's median spacing"""
    auto_coverage: float = 0.9
    """``completion=auto`` skips completion at or above this coverage estimate"""
    normal_k: int = 16
    """neighbours for the PCA normals of the completed cloud"""


@dataclass(frozen=True)
class Completion:
    """A completed cloud in the unit-sphere frame of its input.

    points: (N, 3) float32, observed first then inferred; normals: (N, 3) float32 unit;
    observed: (N,) bool; coverage: the coverage estimate in [0, 1]; gap: the merge distance
    (unit-sphere units); predicted: (n_fine, 3) float32 the raw network output.
    """

    points: np.ndarray
    normals: np.ndarray
    observed: np.ndarray
    coverage: float
    gap: float
    predicted: np.ndarray

    @property
    def n_observed(self) -> int:
        return int(self.observed.sum())

    @property
    def n_inferred(self) -> int:
        return int((~self.observed).sum())

    def to_cloud(self, base: PointCloud | None = None) -> PointCloud:
        """The completed cloud as a ``PointCloud`` (units/meta of ``base`` when given);
        ``meta["observed"]`` holds the (N,) flags."""
        meta = {**(base.meta if base is not None else {}), "observed": self.observed}
        units = base.units if base is not None else "unknown"
        return PointCloud(
            points=self.points, normals=self.normals, units=units, source_format="completion", meta=meta
        )


def resample_indices(n_points: int, n: int, points: np.ndarray, seed: int) -> np.ndarray:
    """Indices of exactly ``n`` points in farthest-point order (the network's seeds are the first
    ``n_coarse``): FPS when there are more, all of them FPS-ordered plus random repeats when fewer."""
    if n_points > n:
        return farthest_point_sample(points, n, seed=seed)
    idx = farthest_point_sample(points, n_points, seed=seed)
    if n_points < n:
        idx = np.concatenate([idx, np.random.default_rng(seed).integers(n_points, size=n - n_points)])
    return idx


def predict(model: CompletionNetwork, partial: Float[np.ndarray, "N 3"], device: str = "cpu") -> np.ndarray:
    """partial (N, 3) float32 unit sphere (N = the network's input_points) -> fine (n_fine, 3) float32."""
    with torch.inference_mode():
        _, fine = model(torch.from_numpy(np.ascontiguousarray(partial, dtype=np.float32))[None].to(device))
    return fine[0].float().cpu().numpy()


def complete(
    model: CompletionNetwork,
    points: Float[np.ndarray, "N 3"],
    options: CompletionOptions = CompletionOptions(),
    seed: int = 0,
    device: str = "cpu",
) -> Completion:
    """points: (N, 3) observed, unit sphere -> ``Completion`` (see module docstring)."""
    p = np.ascontiguousarray(points, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {p.shape}")
    idx = resample_indices(len(p), model.config.input_points, p, seed)
    x = p[idx]
    fine = predict(model, x, device)
    observed = p[np.unique(idx)]
    spacing = knn(observed, observed, 2).dists[:, 1] if len(observed) > 1 else np.ones(1, np.float32)
    gap = float(options.gap_factor * np.median(spacing))
    dist = knn(fine, observed, 1).dists[:, 0]
    far = dist > gap
    coverage = float(1.0 - far.mean())
    inferred = fine[far]
    room = max(options.n_output - len(observed), 0)
    if len(inferred) > room:
        inferred = inferred[farthest_point_sample(inferred, room, seed=seed)]
    merged = np.concatenate([observed, inferred]).astype(np.float32)
    flags = np.zeros(len(merged), dtype=bool)
    flags[: len(observed)] = True
    normals = estimate_normals(PointCloud(points=merged), k=options.normal_k).normals
    return Completion(
        points=merged, normals=normals, observed=flags, coverage=coverage, gap=gap, predicted=fine
    )


def chamfer(a: Float[np.ndarray, "N 3"], b: Float[np.ndarray, "M 3"]) -> dict[str, float]:
    """Symmetric Chamfer distances between point sets: ``cd_l1`` = 0.5 (mean d(a->b) + mean d(b->a))
    (PCN's CD-L1 / 2) and ``cd_l2`` = mean d(a->b)^2 + mean d(b->a)^2 (as FMPNet/PCN report it)."""
    da = knn(np.asarray(a, np.float32), np.asarray(b, np.float32), 1).dists[:, 0].astype(np.float64)
    db = knn(np.asarray(b, np.float32), np.asarray(a, np.float32), 1).dists[:, 0].astype(np.float64)
    return {"cd_l1": 0.5 * (da.mean() + db.mean()), "cd_l2": float((da**2).mean() + (db**2).mean())}


def surface_coverage(
    complete_points: Float[np.ndarray, "M 3"], observed: Float[np.ndarray, "N 3"], tau: float
) -> float:
    """Ground-truth coverage: share of the complete surface samples within ``tau`` of the scan."""
    d = knn(np.asarray(complete_points, np.float32), np.asarray(observed, np.float32), 1).dists[:, 0]
    return float((d <= tau).mean())


__all__ = [
    "Completion",
    "CompletionOptions",
    "chamfer",
    "complete",
    "predict",
    "resample_indices",
    "surface_coverage",
]
