"""Object separation: density-based Euclidean clustering on a voxel grid, and object records.

Algorithm (DBSCAN with ``eps`` one voxel, run on voxels instead of points): points are binned
into voxels ``gap`` wide; a voxel holding fewer than ``min_voxel_points`` points is noise; the
other voxels are joined to their 26 neighbours and the connected components
(``scipy.sparse.csgraph``) are the objects. Neighbours are found by sorted-key lookups, so time
is O(V log V) and memory O(V) in the number of occupied voxels, never a dense grid and never a
pairwise distance list: a 10 M point scan with 1 M occupied voxels clusters in seconds. Two
objects closer than one voxel merge; an object with a gap wider than two voxels splits.

``gap=None`` picks the voxel from the data: ``gap_factor`` x the median nearest-neighbour
spacing of a seeded subsample, at least ``min_gap_share`` of the bounding-box diagonal.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from models.errors import InvalidInput
from models.ops.knn import knn
from models.structures import PointCloud


@dataclass(frozen=True)
class ClusterConfig:
    """How the cleaned scene splits into objects."""

    gap: float | None = None
    """voxel size = the smallest gap that separates two objects (scan units); None: automatic"""
    gap_factor: float = 4.0
    """automatic gap: this many median point spacings"""
    min_gap_share: float = 0.005
    """automatic gap: at least this share of the bounding-box diagonal"""
    min_voxel_points: int = 1
    """voxels with fewer points are noise (DBSCAN's min_samples)"""
    min_object_points: int = 200
    """objects with fewer points are debris"""
    min_object_size: float = 0.0
    """objects whose largest bounding-box extent is below this (scan units) are debris"""
    max_objects: int = 64
    """at most this many objects are kept (largest first)"""
    spacing_sample: int = 20_000
    """points used to measure the median spacing"""
    seed: int = 0
    """seed of the spacing subsample"""

    def __post_init__(self) -> None:
        if self.gap is not None and not self.gap > 0:
            raise InvalidInput(f"gap must be > 0, got {self.gap}", code="invalid_option")
        if self.min_object_points < 1 or self.max_objects < 1 or self.min_voxel_points < 1:
            raise InvalidInput(
                "min_object_points, max_objects and min_voxel_points must be >= 1", code="invalid_option"
            )


@dataclass(frozen=True)
class SceneObject:
    """One separated object. Coordinates in the scan's true frame (offset added) and units."""

    index: int
    """0 = the largest object (by points), then descending"""
    name: str
    """``object_NN``"""
    point_count: int
    """points of the (cleaned, possibly subsampled) scene in this object"""
    bbox_min: tuple[float, float, float]
    """lower corner, true frame"""
    bbox_max: tuple[float, float, float]
    """upper corner, true frame"""
    centroid: tuple[float, float, float]
    """mean point, true frame"""

    @property
    def size(self) -> tuple[float, float, float]:
        """Extent of the bounding box along x, y and z, in the scan's units."""
        lo, hi = self.bbox_min, self.bbox_max
        return (hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])

    def to_dict(self) -> dict:
        """The record as a JSON-ready dict, ``size`` included."""
        return {**asdict(self), "size": list(self.size)}


def automatic_gap(points: np.ndarray, config: ClusterConfig) -> float:
    """``gap_factor`` x median nearest-neighbour distance, at least ``min_gap_share`` x diagonal."""
    rng = np.random.default_rng(config.seed)
    sample = (
        points
        if len(points) <= config.spacing_sample
        else points[rng.choice(len(points), config.spacing_sample, replace=False)]
    )
    diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    spacing = float(np.median(knn(sample, points, 2).dists[:, 1])) if len(points) > 1 else 0.0
    return max(config.gap_factor * spacing, config.min_gap_share * diag, 1e-12)


_HALF_NEIGHBOURS = np.array(
    [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if (a, b, c) > (0, 0, 0)],
    dtype=np.int64,
)  # 13 of the 26 neighbour offsets: each voxel pair is looked up once


def voxel_labels(points: np.ndarray, gap: float, min_voxel_points: int = 1) -> np.ndarray:
    """(N,) int64 component label of every point (-1 for noise voxels), 26-connected voxels."""
    p = np.asarray(points, dtype=np.float64)
    keys = np.floor((p - p.min(axis=0)) / gap).astype(np.int64) + 1  # +1: neighbours never go negative
    dims = keys.max(axis=0) + 2
    lin = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    voxels, inverse, counts = np.unique(lin, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    dense = counts >= min_voxel_points
    vox = voxels[dense]
    vid = np.cumsum(dense) - 1  # voxel index -> dense voxel index
    cells = np.stack([vox // (dims[1] * dims[2]), (vox // dims[2]) % dims[1], vox % dims[2]], axis=1)
    rows, cols = [], []
    for off in _HALF_NEIGHBOURS:
        nb = cells + off
        nb_lin = (nb[:, 0] * dims[1] + nb[:, 1]) * dims[2] + nb[:, 2]
        pos = np.searchsorted(vox, nb_lin)
        pos_c = np.minimum(pos, len(vox) - 1)
        hit = vox[pos_c] == nb_lin
        rows.append(np.flatnonzero(hit))
        cols.append(pos_c[hit])
    r = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    c = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    graph = coo_matrix((np.ones(len(r), dtype=np.int8), (r, c)), shape=(len(vox), len(vox)))
    _, comp = connected_components(graph, directed=False)
    labels = np.full(len(p), -1, dtype=np.int64)
    ok = dense[inverse]
    labels[ok] = comp[vid[inverse[ok]]]
    return labels


def segment_objects(
    cloud: PointCloud, config: ClusterConfig = ClusterConfig()
) -> tuple[list[SceneObject], np.ndarray, dict]:
    """Split ``cloud`` into objects: (records sorted by point count, (N,) int64 object index of
    every point with -1 for noise and debris, report {"gap", "clusters", "objects", "debris_points",
    "noise_points"}).
    """
    if len(cloud) == 0:
        raise InvalidInput("no points left to separate into objects", code="no_points")
    pts = cloud.points
    gap = config.gap if config.gap is not None else automatic_gap(pts, config)
    labels = voxel_labels(pts, gap, config.min_voxel_points)
    noise = int((labels < 0).sum())
    valid = labels >= 0
    n_comp = int(labels.max()) + 1 if valid.any() else 0
    counts = np.bincount(labels[valid], minlength=n_comp)
    lo = np.full((n_comp, 3), np.inf)
    hi = np.full((n_comp, 3), -np.inf)
    lab = labels[valid]
    p = pts[valid].astype(np.float64)
    for a in range(3):
        np.minimum.at(lo[:, a], lab, p[:, a])
        np.maximum.at(hi[:, a], lab, p[:, a])
    sums = np.stack([np.bincount(lab, weights=p[:, a], minlength=n_comp) for a in range(3)], axis=1)
    order = np.argsort(-counts, kind="stable")
    keep = [
        c
        for c in order
        if counts[c] >= config.min_object_points and (hi[c] - lo[c]).max() >= config.min_object_size
    ]
    keep = keep[: config.max_objects]
    remap = np.full(n_comp, -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    index = np.full(len(pts), -1, dtype=np.int64)
    index[valid] = remap[lab]
    offset = np.asarray(cloud.offset, dtype=np.float64)
    objects = [
        SceneObject(
            index=i,
            name=f"object_{i:02d}",
            point_count=int(counts[c]),
            bbox_min=tuple((lo[c] + offset).tolist()),
            bbox_max=tuple((hi[c] + offset).tolist()),
            centroid=tuple((sums[c] / counts[c] + offset).tolist()),
        )
        for i, c in enumerate(keep)
    ]
    report = {
        "gap": gap,
        "clusters": n_comp,
        "objects": len(objects),
        "noise_points": noise,
        "debris_points": int(valid.sum() - sum(counts[c] for c in keep)),
    }
    return objects, index, report
