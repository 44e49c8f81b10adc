"""``c2r3d evaluate``: a mesh against a reference, after putting both in one unit.

A GLB records its unit (metres, as glTF requires) and its frame, which the reader undoes; an STL,
OFF or PLY records neither, so a reference in millimetres read as metres would score a correct
mesh at zero. Both meshes are brought into the prediction's unit when both units are known
(given, or recorded by the file); when either is only assumed, a bounding box that differs from
the other's by ``SCALE_MISMATCH`` or more is refused with ``scale_mismatch``, which names the
options that say the units.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from models.errors import InvalidInput
from models.metrics.compare import compare_meshes
from models.metrics.quality import mesh_quality
from models.metrics.solidity import reference_solidity, solidity
from models.structures import METRES_PER_UNIT, Mesh

#: ratio of bounding-box diagonals from which two meshes are taken to be in different units
SCALE_MISMATCH = 5.0


def _diagonal(mesh: Mesh) -> float:
    v = np.asarray(mesh.vertices, np.float64)
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def in_units(mesh: Mesh, units: str) -> Mesh:
    """``mesh`` with its vertices converted into ``units`` (itself when either unit is unknown)."""
    if mesh.units == units or "unknown" in (mesh.units, units):
        return mesh
    factor = METRES_PER_UNIT[mesh.units] / METRES_PER_UNIT[units]
    return replace(mesh, vertices=np.asarray(mesh.vertices, np.float64) * factor, units=units)


def align_units(pred: Mesh, ref: Mesh, pred_known: bool, ref_known: bool) -> tuple[Mesh, dict]:
    """The reference in the prediction's unit and a report (units, whether each was known, the
    diagonal ratio, warnings). ``pred_known``/``ref_known``: the unit was given or recorded by
    the file rather than assumed. Raises ``scale_mismatch`` when a unit was assumed and the boxes
    differ by ``SCALE_MISMATCH`` or more.
    """
    both_known = pred_known and ref_known
    aligned = in_units(ref, pred.units) if both_known else ref
    ratio = _diagonal(pred) / max(_diagonal(aligned), 1e-300)
    mismatched = ratio >= SCALE_MISMATCH or ratio <= 1.0 / SCALE_MISMATCH
    report: dict = {
        "units": pred.units,
        "prediction_units": {"unit": pred.units, "known": pred_known},
        "reference_units": {"unit": ref.units, "known": ref_known},
        "diagonal_ratio": ratio,
        "warnings": [],
    }
    if mismatched:
        message = (
            f"the prediction's box is {ratio:.3g} times the reference's "
            f"(prediction in {pred.units}{'' if pred_known else ' (assumed)'}, "
            f"reference in {ref.units}{'' if ref_known else ' (assumed)'})"
        )
        if not both_known:
            raise InvalidInput(
                message + ": say the units with --units and --reference-units",
                code="scale_mismatch",
                details={
                    "diagonal_ratio": ratio,
                    "prediction_units": pred.units,
                    "reference_units": ref.units,
                },
            )
        report["warnings"].append({"code": "scale_mismatch", "message": message})
    return aligned, report


def evaluate_meshes(
    pred: Mesh,
    ref: Mesh,
    *,
    pred_known: bool,
    ref_known: bool,
    samples: int = 100_000,
    seed: int = 0,
    normalise: str = "unit_cube",
    scanner_positions: np.ndarray | None = None,
) -> dict:
    """Every metric of ``evaluate``: units, compare (surface, IoU), solidity of the prediction,
    the reference's solidity block (volume ratio, genus error, seen/unseen completeness when
    ``scanner_positions`` in the prediction's frame and unit are given), both meshes' quality.
    """
    aligned, units = align_units(pred, ref, pred_known, ref_known)
    quality, reference_quality = mesh_quality(pred), mesh_quality(aligned)
    return {
        "units": units,
        "compare": compare_meshes(
            pred, aligned, n_samples=samples, seed=seed, normalise=normalise, iou_points=samples
        ),
        "solidity": solidity(pred, pred.units, quality, seed=seed),
        "reference_solidity": reference_solidity(
            pred, aligned, scanner_positions, seed=seed, quality=quality, reference_quality=reference_quality
        ),
        "quality": quality,
        "reference_quality": reference_quality,
    }


__all__ = ["SCALE_MISMATCH", "align_units", "evaluate_meshes", "in_units"]
