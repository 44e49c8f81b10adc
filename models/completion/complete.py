"""Inference of the completion network: observed points kept, predicted points fill the gaps.

``complete(model, points, options, seed)`` on a cloud in the unit sphere:

1. **outlier filter**: a point whose mean distance to its ``outlier_k`` nearest neighbours exceeds
   ``outlier_factor x`` the median of that score is dropped (a robust rule: the pipeline's
   ``clean`` uses mean + 3 std, which the outliers of a noisy scan inflate themselves; the
   farthest-point sampler below would then pick every surviving outlier as a seed). Dropped points
   are neither network input nor observed output;
2. **noise estimate**: the median over points of the RMS distance of the ``noise_k`` nearest
   neighbours to their PCA plane, divided by the median nearest-neighbour spacing (a scan of a
   smooth surface has 0; ranging noise raises it). ``completion=auto`` skips completion at or
   above ``auto_noise`` (``use_completion``; threshold from bench/completion.py per preset);
3. the input is resampled to the network's ``input_points`` (FPS; repeats when fewer) and the
   network predicts a complete cloud of ``n_fine`` points in the same frame;
4. **merge**: the output keeps distinct FPS-resampled input points exactly (flag *observed*) and
   adds the predicted points farther than ``gap`` from every kept observed point (flag
   *inferred*), where ``gap = gap_factor x`` the median nearest-neighbour spacing of the first
   pass's observed points. When there are more inferred points than there is room, FPS picks
   them so they stay evenly spread;
5. **coverage estimate**: the share of the first pass's predicted complete surface that lies
   within ``gap`` of the scan. The network's prediction stands in for the unknown complete
   part; ``completion=auto`` skips completion when this is at least ``auto_coverage``;
6. **output count**: ``density="fixed"`` caps the cloud at ``n_output`` (3000) points.
   ``density="adaptive"`` sizes it to the part: the estimated area of the predicted complete
   surface times the scan's own surface density (both from the distance to the
   ``density_k``-th neighbour, density = k / (pi r_k^2)), i.e. the points the whole part needs at
   the spacing the scan resolved, clipped to [``min_output``, ``max_output``]. Bigger parts (more
   area at the scanner's step) and finer scans get more points. More points than one pass gives
   come from further decoder passes on other FPS subsets (other start points), up to
   ``max_passes``; the observed share of the count follows the coverage estimate;
7. unit normals of the merged cloud by ``models.preprocess.estimate_normals`` (PCA over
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
from models.preprocess import estimate_normals, farthest_point_sample, noise_estimate
from models.structures import PointCloud

DENSITY_MODES = ("fixed", "adaptive")


@dataclass(frozen=True)
class CompletionOptions:
    """How a completion is filtered, merged, sized and judged."""

    n_output: int = 3000
    """most points in the completed cloud (observed + inferred) with ``density="fixed"``"""
    density: str = "fixed"
    """``fixed``: at most ``n_output`` points; ``adaptive``: a count from the part (module doc)"""
    min_output: int = 2048
    """fewest points of an adaptive completion"""
    max_output: int = 8192
    """most points of an adaptive completion"""
    max_passes: int = 4
    """most decoder passes of an adaptive completion (each gives ``n_fine`` predicted points)"""
    density_k: int = 8
    """neighbour whose distance gives the local surface density (k / (pi r_k^2))"""
    gap_factor: float = 1.5
    """a predicted point counts as covered when closer than this x the scan's median spacing"""
    auto_coverage: float = 0.97
    """``completion=auto`` skips completion at or above this coverage estimate: dense partial
    scans estimate below it and their meshes still gain from completion (docs/completion.md)"""
    auto_noise: float | None = None
    """``completion=auto`` skips completion at or above this noise estimate; None: never"""
    outlier_k: int = 8
    """neighbours whose mean distance scores each point for the outlier filter"""
    outlier_factor: float | None = 3.0
    """drop points scoring above this x the median score; None keeps every point"""
    noise_k: int = 16
    """neighbours of the PCA plane in the noise estimate"""
    normal_k: int = 16
    """neighbours for the PCA normals of the completed cloud"""


@dataclass(frozen=True)
class Completion:
    """A completed cloud in the unit-sphere frame of its input.

    points: (N, 3) float32, observed first then inferred; normals: (N, 3) float32 unit;
    observed: (N,) bool; coverage: the coverage estimate in [0, 1]; gap: the merge distance
    (unit-sphere units); predicted: (P, 3) float32 the raw network output (P = passes x n_fine);
    noise: the noise estimate; outliers: input points the filter dropped; target: the output
    count asked for (``n_output`` or the adaptive count); passes: decoder passes run.
    """

    points: np.ndarray
    normals: np.ndarray
    observed: np.ndarray
    coverage: float
    gap: float
    predicted: np.ndarray
    noise: float = 0.0
    outliers: int = 0
    target: int = 0
    passes: int = 1

    @property
    def n_observed(self) -> int:
        """Points taken over from the input (the first ``n_observed`` rows of ``points``)."""
        return int(self.observed.sum())

    @property
    def n_inferred(self) -> int:
        """Points the network added where the input had none (the rows after the observed ones)."""
        return int((~self.observed).sum())

    def to_cloud(self, base: PointCloud | None = None) -> PointCloud:
        """The completed cloud as a ``PointCloud`` (units/meta of ``base`` when given);
        ``meta["observed"]`` holds the (N,) flags.
        """
        meta = {**(base.meta if base is not None else {}), "observed": self.observed}
        units = base.units if base is not None else "unknown"
        return PointCloud(
            points=self.points, normals=self.normals, units=units, source_format="completion", meta=meta
        )


def use_completion(result: Completion, options: CompletionOptions) -> bool:
    """``completion=auto``'s rule: use the completed cloud when the scan misses part of the surface
    (coverage estimate below ``auto_coverage``) and is not too noisy to complete (noise estimate
    below ``auto_noise``; the network was not good on such scans, docs/completion.md).
    """
    if result.coverage >= options.auto_coverage:
        return False
    return options.auto_noise is None or result.noise < options.auto_noise


def outlier_mask(points: Float[np.ndarray, "N 3"], k: int, factor: float | None) -> np.ndarray:
    """(N,) bool, True for points to keep: mean distance to the ``k`` nearest others at most
    ``factor x`` its median over the cloud (all True when ``factor`` is None or too few points).
    """
    n = len(points)
    if factor is None or n <= k + 1:
        return np.ones(n, dtype=bool)
    score = knn(points, points, k + 1).dists[:, 1:].astype(np.float64).mean(axis=1)
    return score <= factor * np.median(score)


def surface_density(points: Float[np.ndarray, "N 3"], k: int) -> float:
    """Points per unit area of a surface sample: median of k / (pi r_k^2) over the points."""
    p = np.asarray(points, dtype=np.float32)
    k = min(k, len(p) - 1)
    if k < 1:
        return 0.0
    r = knn(p, p, k + 1).dists[:, k].astype(np.float64)
    r = r[r > 0]
    return float(np.median(k / (np.pi * r**2))) if len(r) else 0.0


def adaptive_count(
    predicted: Float[np.ndarray, "P 3"], observed: Float[np.ndarray, "N 3"], options: CompletionOptions
) -> int:
    """The points a part needs: area of the predicted complete surface (its count over its own
    density) times the scan's density, clipped to [``min_output``, ``max_output``].
    """
    rho_pred = surface_density(predicted, options.density_k)
    rho_obs = surface_density(observed, options.density_k)
    if rho_pred <= 0 or rho_obs <= 0:
        return options.min_output
    area = len(predicted) / rho_pred
    return int(np.clip(round(area * rho_obs), options.min_output, options.max_output))


def resample_indices(n_points: int, n: int, points: np.ndarray, seed: int) -> np.ndarray:
    """Indices of exactly ``n`` points in farthest-point order (the network's seeds are the first
    ``n_coarse``): FPS when there are more, all of them FPS-ordered plus random repeats when fewer.
    """
    if n_points > n:
        return farthest_point_sample(points, n, seed=seed)
    idx = farthest_point_sample(points, n_points, seed=seed)
    if n_points < n:
        idx = np.concatenate([idx, np.random.default_rng(seed).integers(n_points, size=n - n_points)])
    return idx


def predict(model: CompletionNetwork, partial: Float[np.ndarray, "N 3"], device: str = "cpu") -> np.ndarray:
    """Partial (N, 3) float32 unit sphere (N = the network's input_points) -> fine (n_fine, 3) float32."""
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
    if options.density not in DENSITY_MODES:
        raise ValueError(f"density must be one of {DENSITY_MODES}, got {options.density!r}")
    keep = outlier_mask(p, options.outlier_k, options.outlier_factor)
    if keep.sum() >= model.config.n_coarse:  # never filter a scan down below the network's seeds
        p = p[keep]
    outliers = len(keep) - len(p)
    noise = noise_estimate(p, options.noise_k, seed=seed)
    n_in = model.config.input_points
    idx = resample_indices(len(p), n_in, p, seed)
    fine = predict(model, p[idx], device)
    first = np.unique(idx)
    spacing = knn(p[first], p[first], 2).dists[:, 1] if len(first) > 1 else np.ones(1, np.float32)
    gap = float(options.gap_factor * np.median(spacing))
    coverage = float(1.0 - (knn(fine, p[first], 1).dists[:, 0] > gap).mean())

    predicted, observed_idx, passes = [fine], [first], 1
    if options.density == "adaptive":
        target = adaptive_count(fine, p, options)
        # each pass adds about (1 - coverage) x n_fine new inferred points and n_in observed ones
        wanted = int(np.ceil(target / max(len(fine), 1)))
        passes = int(np.clip(wanted, 1, options.max_passes))
        for j in range(1, passes):
            more = resample_indices(len(p), n_in, p, seed + j)
            predicted.append(predict(model, p[more], device))
            observed_idx.append(more)
        n_obs = min(len(p), int(round(target * coverage)))
    else:
        target = options.n_output
        n_obs = len(first)
    observed = p[np.unique(np.concatenate(observed_idx))]
    if len(observed) > n_obs:
        observed = observed[farthest_point_sample(observed, n_obs, seed=seed)]
    pred = np.concatenate(predicted)
    inferred = pred[knn(pred, observed, 1).dists[:, 0] > gap]
    room = max(target - len(observed), 0)
    if len(inferred) > room:
        inferred = inferred[farthest_point_sample(inferred, room, seed=seed)]
    merged = np.concatenate([observed, inferred]).astype(np.float32)
    flags = np.zeros(len(merged), dtype=bool)
    flags[: len(observed)] = True
    normals = estimate_normals(PointCloud(points=merged), k=options.normal_k).normals
    assert normals is not None  # estimate_normals always sets them
    return Completion(
        points=merged,
        normals=normals,
        observed=flags,
        coverage=coverage,
        gap=gap,
        predicted=pred,
        noise=noise,
        outliers=outliers,
        target=int(target),
        passes=passes,
    )


def chamfer(a: Float[np.ndarray, "N 3"], b: Float[np.ndarray, "M 3"]) -> dict[str, float]:
    """Symmetric Chamfer distances between point sets: ``cd_l1`` = 0.5 (mean d(a->b) + mean d(b->a))
    (PCN's CD-L1 / 2) and ``cd_l2`` = mean d(a->b)^2 + mean d(b->a)^2 (as FMPNet/PCN report it).
    """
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
    "DENSITY_MODES",
    "Completion",
    "CompletionOptions",
    "adaptive_count",
    "chamfer",
    "complete",
    "outlier_mask",
    "predict",
    "resample_indices",
    "surface_coverage",
    "surface_density",
    "use_completion",
]
