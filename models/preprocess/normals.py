"""Normal estimation (PCA over k neighbours) and consistent orientation.

Orientation strategy, in order of preference:

1. towards the scanner: when ``cloud.scanner_positions`` is set, each normal is flipped to face
   its own scanner (``scan_index``) or, without a valid index, the nearest scanner position. A
   surface point is always seen from the outside, so this is exact for real scans.
2. otherwise a global propagation in the spirit of Hoppe et al. 1992 (and open3d's
   ``orient_normals_consistent_tangent_plane``): a minimum spanning tree of the kNN graph with
   edge weight ``1 - |n_i . n_j|`` (propagate across near-parallel normals first), signs carried
   from the root along the tree by pointer jumping (vectorised, O(N log depth)); then each
   connected component is flipped as a whole so that most of its normals point away from its
   centroid. scipy's csgraph makes this ~1-2 s per 100k points on one core, where open3d takes
   ~10 s (../shared/NOTES.md).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int

from models.errors import InvalidInput
from models.ops.knn import knn
from models.ops.parity import propagate_parity
from models.structures import PointCloud

#: neighbours per point in the orientation graph (fewer than for PCA: the MST needs only a
#: connected, local graph, and every extra edge costs sort time)
ORIENT_K = 8


def pca_normals(points: Float[np.ndarray, "N 3"], k: int = 16) -> Float[np.ndarray, "N 3"]:
    """Unoriented unit normals: the eigenvector of the smallest covariance eigenvalue of each
    point's ``k`` nearest neighbours (itself included). Returns (N, 3) float32.
    """
    p = np.asarray(points, dtype=np.float32)
    k = min(k, len(p))
    idx = knn(p, p, k).idx
    nbrs = p[idx].astype(np.float64)  # (N, k, 3)
    nbrs -= nbrs.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nbrs, nbrs)
    _, vecs = np.linalg.eigh(cov)  # ascending eigenvalues
    return np.ascontiguousarray(vecs[:, :, 0], dtype=np.float32)


def orient_towards_viewpoints(
    points: Float[np.ndarray, "N 3"],
    normals: Float[np.ndarray, "N 3"],
    scanner_positions: Float[np.ndarray, "S 3"],
    scan_index: Int[np.ndarray, " N"] | None = None,
) -> Float[np.ndarray, "N 3"]:
    """Flip each normal to face its scanner: ``scanner_positions[scan_index]`` where the index is
    valid, the nearest scanner position otherwise. Returns (N, 3) float32.
    """
    p = np.asarray(points, dtype=np.float64)
    sp = np.asarray(scanner_positions, dtype=np.float64).reshape(-1, 3)
    view = np.empty_like(p)
    valid = np.zeros(len(p), dtype=bool)
    if scan_index is not None:
        si = np.asarray(scan_index)
        valid = (si >= 0) & (si < len(sp))
        view[valid] = sp[si[valid]]
    if not valid.all():
        nearest = knn(p[~valid], sp, 1).idx[:, 0]
        view[~valid] = sp[nearest]
    n = np.asarray(normals, dtype=np.float32).copy()
    flip = np.einsum("ij,ij->i", n.astype(np.float64), view - p) < 0
    n[flip] *= -1
    return n


def orient_consistently(
    points: Float[np.ndarray, "N 3"], normals: Float[np.ndarray, "N 3"], k: int = ORIENT_K
) -> Float[np.ndarray, "N 3"]:
    """Globally consistent orientation without viewpoints (MST propagation, then each connected
    component flipped so most normals point away from its centroid). Returns (N, 3) float32.
    """
    p = np.asarray(points, dtype=np.float32)
    n = np.asarray(normals, dtype=np.float32)
    total = len(p)
    if total < 2:
        return n.copy()
    k_eff = min(k + 1, total)
    idx = knn(p, p, k_eff).idx[:, 1:]  # drop self
    rows = np.repeat(np.arange(total), k_eff - 1)
    cols = idx.reshape(-1)
    dots = np.einsum("ij,ij->i", n[rows], n[cols])
    flip, labels = propagate_parity(total, rows, cols, dots < 0, weights=1.0 - np.abs(dots))
    n_comp = int(labels.max()) + 1
    out = np.where(flip[:, None], -n, n)

    # per component: most normals point away from the component's centroid
    # float64: bincount with weights sums floats (numpy's stubs say intp)
    centroid: np.ndarray = np.stack([np.bincount(labels, weights=p[:, i]) for i in range(3)], axis=1)
    centroid /= np.bincount(labels)[:, None]
    outward = np.sign(np.einsum("ij,ij->i", out.astype(np.float64), p - centroid[labels]))
    vote = np.bincount(labels, weights=outward, minlength=n_comp)
    out[vote[labels] < 0] *= -1
    return np.ascontiguousarray(out, dtype=np.float32)


def estimate_normals(cloud: PointCloud, k: int = 16) -> PointCloud:
    """``cloud`` with PCA normals over ``k`` neighbours, consistently oriented (see module doc):
    towards ``cloud.scanner_positions`` when present, otherwise outward by MST propagation.

    Any existing normals are replaced. Raises ``InvalidInput(code="too_few_points")`` below 3
    points.
    """
    if len(cloud) < 3:
        raise InvalidInput(f"{len(cloud)} points, at least 3 are needed for normals", code="too_few_points")
    normals = pca_normals(cloud.points, k)
    if cloud.scanner_positions is not None and len(cloud.scanner_positions) > 0:
        normals = orient_towards_viewpoints(cloud.points, normals, cloud.scanner_positions, cloud.scan_index)
    else:
        normals = orient_consistently(cloud.points, normals)
    return cloud.with_points(cloud.points, normals=normals)


def noise_estimate(points: Float[np.ndarray, "N 3"], k: int = 16, sample: int = 4096, seed: int = 0) -> float:
    """Median RMS distance of each point's ``k`` neighbours to their PCA plane, over the median
    nearest-neighbour spacing (at most ``sample`` query points, drawn with ``seed``); 0 below k points.
    """
    p = np.asarray(points, dtype=np.float32)
    if len(p) <= k:
        return 0.0
    q = p if len(p) <= sample else p[np.random.default_rng(seed).choice(len(p), sample, replace=False)]
    nn = knn(q, p, k)
    spacing = float(np.median(nn.dists[:, 1]))
    if spacing <= 0:
        return 0.0
    nbr = p[nn.idx].astype(np.float64)  # (Q, k, 3)
    centred = nbr - nbr.mean(axis=1, keepdims=True)
    smallest = np.linalg.eigvalsh(np.einsum("qki,qkj->qij", centred, centred) / k)[:, 0]
    return float(np.median(np.sqrt(np.clip(smallest, 0.0, None))) / spacing)


def view_noise_estimate(
    points: Float[np.ndarray, "N 3"],
    scan_index: np.ndarray | None,
    k: int = 16,
    sample: int = 4096,
    seed: int = 0,
) -> float:
    """``noise_estimate`` of each scanner view on its own, averaged with the views' point counts as
    weights; the whole cloud's estimate when ``scan_index`` (N,) is None, has one view, or no view
    has more than ``2 k`` points.

    Ranging noise is a property of each view. Over the merged cloud, a thin wall seen from both
    sides (a beam's web) puts both faces in one neighbourhood and reads as noise (a clean two-view
    scan of the test split's beam did; tests/models/preprocess/test_normals.py shows it on a wall).
    """
    p = np.asarray(points, dtype=np.float32)
    if scan_index is None:
        return noise_estimate(p, k, sample, seed)
    views = np.asarray(scan_index).reshape(-1)
    if len(views) != len(p):
        raise InvalidInput(f"scan_index has {len(views)} entries for {len(p)} points", code="invalid_option")
    labels, counts = np.unique(views, return_counts=True)
    usable = [(label, n) for label, n in zip(labels, counts) if n > 2 * k]
    if len(labels) < 2 or not usable:
        return noise_estimate(p, k, sample, seed)
    total = sum(int(n) for _, n in usable)
    return float(
        sum(int(n) * noise_estimate(p[views == label], k, sample, seed) for label, n in usable) / total
    )
