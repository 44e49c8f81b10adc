"""Reference-based surface metrics, following Occupancy Networks (Mescheder et al. 2019,
``im2mesh/eval.py``):

- both meshes are sampled with ``n_samples`` area-uniform surface points (with face normals),
  with the same seed, so identical meshes score exactly chamfer 0 and F-score 1;
- accuracy = distances from predicted samples to the nearest reference sample, completeness =
  reference to prediction (nearest neighbour between the two sample sets, as ONet does);
- ``chamfer_l1`` = (mean accuracy + mean completeness) / 2 of the Euclidean distances;
- ``chamfer_l2`` = (mean accuracy^2 + mean completeness^2) / 2 (squared distances);
- ``normal_consistency`` = mean over both directions of |n_p . n_q| at the nearest neighbours
  (absolute value: ONet ignores orientation, so a flipped mesh is not penalised here; the
  mesh_quality volume sign catches that);
- ``precision@tau`` = share of predicted samples within tau of the reference, ``recall@tau`` the
  converse, ``fscore@tau`` their harmonic mean (Tatarchenko et al. 2019);
- ``hausdorff`` = max of both directed maxima over the samples (a sampled lower bound);
- ``iou``: volumetric IoU on ``iou_points`` points drawn uniformly in the union of both bounding
  boxes, inside = libigl fast winding number > 0.5 (robust to small holes and self-
  intersections, float64 V/Q, int64 F). ONet evaluates IoU against precomputed points in the
  ShapeNet box instead; for the analytic cases the two agree. ``iou_watertight`` says whether
  both meshes are watertight: for open meshes the winding number still gives a number, but
  treat it with care.

``normalise="unit_cube"`` divides every length by the longest side of the REFERENCE bounding box
(after centring on it), so the taus are fractions of the part's size, independent of units;
``"none"`` keeps the meshes' own units.
"""

from __future__ import annotations

import igl
import numpy as np

from models.errors import InvalidInput
from models.metrics.sampling import sample_surface
from models.ops.knn import KnnIndex
from models.ops.topology import is_watertight
from models.structures import Mesh

DEFAULT_TAUS = (0.005, 0.01, 0.02)

#: how lengths are made comparable between parts: name -> (reference vertices -> (centre, length))
NORMALISERS = {
    "unit_cube": lambda v: (
        0.5 * (v.min(axis=0) + v.max(axis=0)),
        float((v.max(axis=0) - v.min(axis=0)).max()),
    ),
    "none": lambda v: (np.zeros(3), 1.0),
}


def tau_key(name: str, tau: float) -> str:
    """Dictionary key for a per-tau metric, e.g. ``fscore@0.01``."""
    return f"{name}@{tau:g}"


def winding_inside(mesh: Mesh, queries: np.ndarray) -> np.ndarray:
    """(M,) bool: generalised winding number of ``mesh`` at ``queries (M, 3)`` exceeds 0.5."""
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    q = np.ascontiguousarray(queries, dtype=np.float64)
    return igl.fast_winding_number(v, f, q) > 0.5


def volumetric_iou(pred: Mesh, ref: Mesh, n_points: int = 100_000, seed: int = 0) -> float:
    """IoU of the solids bounded by ``pred`` and ``ref`` (winding-number inside test), estimated
    on ``n_points`` uniform points in the union of their bounding boxes.
    """
    lo = np.minimum(pred.vertices.min(axis=0), ref.vertices.min(axis=0))
    hi = np.maximum(pred.vertices.max(axis=0), ref.vertices.max(axis=0))
    q = np.random.default_rng(seed).uniform(lo, hi, size=(n_points, 3))
    a, b = winding_inside(pred, q), winding_inside(ref, q)
    union = int((a | b).sum())
    return float((a & b).sum() / union) if union else 0.0


def _scaled(mesh: Mesh, center: np.ndarray, length: float) -> Mesh:
    return Mesh(vertices=(np.asarray(mesh.vertices, np.float64) - center) / length, faces=mesh.faces)


def compare_meshes(
    pred: Mesh,
    ref: Mesh,
    *,
    n_samples: int = 100_000,
    taus: tuple[float, ...] = DEFAULT_TAUS,
    seed: int = 0,
    normalise: str = "unit_cube",
    iou_points: int = 100_000,
) -> dict:
    """Every reference metric of ``pred`` against ``ref`` as a JSON-serialisable dict (see the
    module docstring for definitions and conventions).

    Keys: chamfer_l1, chamfer_l2, normal_consistency, hausdorff, fscore@tau, precision@tau,
    recall@tau for each tau, iou (None when ``iou_points`` is 0), iou_watertight, normalise,
    scale (the length everything was divided by). Raises ``InvalidInput`` with ``empty_mesh``
    when either mesh has no area, ``invalid_option`` for an unknown ``normalise``.
    """
    if normalise not in NORMALISERS:
        raise InvalidInput(
            f"normalise must be one of {sorted(NORMALISERS)}, got {normalise!r}", code="invalid_option"
        )
    if len(ref.vertices) == 0 or len(ref.faces) == 0 or len(pred.faces) == 0:
        raise InvalidInput("cannot compare an empty mesh", code="empty_mesh")
    center, length = NORMALISERS[normalise](np.asarray(ref.vertices, np.float64))
    if not length > 0:
        raise InvalidInput("the reference mesh has no extent", code="empty_mesh")
    pred_n, ref_n = _scaled(pred, center, length), _scaled(ref, center, length)

    p_pts, p_nrm = sample_surface(pred_n, n_samples, seed=seed)
    # the same seed for both: identical meshes give identical samples, hence exactly 0 / 1
    r_pts, r_nrm = sample_surface(ref_n, n_samples, seed=seed)
    to_ref = KnnIndex(r_pts).query(p_pts, 1)
    to_pred = KnnIndex(p_pts).query(r_pts, 1)
    acc = to_ref.dists[:, 0].astype(np.float64)
    comp = to_pred.dists[:, 0].astype(np.float64)
    nc_acc = np.abs(np.einsum("ij,ij->i", p_nrm, r_nrm[to_ref.idx[:, 0]]))
    nc_comp = np.abs(np.einsum("ij,ij->i", r_nrm, p_nrm[to_pred.idx[:, 0]]))

    out: dict = {
        "chamfer_l1": float(0.5 * (acc.mean() + comp.mean())),
        "chamfer_l2": float(0.5 * ((acc**2).mean() + (comp**2).mean())),
        "normal_consistency": float(0.5 * (nc_acc.mean() + nc_comp.mean())),
        "hausdorff": float(max(acc.max(), comp.max())),
    }
    for tau in taus:
        precision = float((acc < tau).mean())
        recall = float((comp < tau).mean())
        f = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
        out[tau_key("precision", tau)] = precision
        out[tau_key("recall", tau)] = recall
        out[tau_key("fscore", tau)] = float(f)
    out["iou"] = volumetric_iou(pred_n, ref_n, iou_points, seed=seed + 2) if iou_points > 0 else None
    out["iou_watertight"] = bool(
        is_watertight(pred.vertices, pred.faces) and is_watertight(ref.vertices, ref.faces)
    )
    out["normalise"] = normalise
    out["scale"] = float(length)
    return out
