"""What the pipeline takes from a method's result after de-normalisation: the completed cloud and
the completion / provenance metrics. Torch-free, so the pipeline can call it for every method.
"""

from __future__ import annotations

import numpy as np

from models.completion.provenance import provenance_summary
from models.methods import MethodResult
from models.structures import Mesh, PointCloud, Transform


def completion_outputs(
    result: MethodResult, local: Mesh, transform: Transform, cloud: PointCloud
) -> tuple[PointCloud | None, dict]:
    """For the pipeline: (the completed cloud in the scan's frame and units with the scan's
    ``offset``, or None; metrics entries ``{"completion": ..., "provenance": ...}`` (empty when the
    method reports neither)). ``result``: what the method returned; ``local``: its mesh
    de-normalised.
    """
    metrics: dict = {}
    info = result.report.get("completion")
    if info:
        metrics["completion"] = dict(info)
    summary = provenance_summary(local)
    if summary is not None:
        metrics["provenance"] = summary
    unit_cloud = result.completed
    if unit_cloud is None:
        return None, metrics
    observed = np.asarray(unit_cloud.meta.get("observed", np.zeros(len(unit_cloud), bool)))
    completed = PointCloud(
        points=transform.inverse_points(unit_cloud.points).astype(np.float32),
        normals=unit_cloud.normals,
        units=cloud.units,
        offset=np.asarray(cloud.offset, dtype=np.float64),
        source_format="completion",
        meta={"observed": observed, "coverage_estimate": info.get("coverage_estimate") if info else None},
    )
    return completed, metrics


__all__ = ["completion_outputs"]
