"""Face budgets and levels of detail: smooth once, decimate to the budget, derive the LODs.

Order of operations (decided): smoothing runs on the full-resolution mesh (it is where the
marching-cubes staircase lives), then the mesh is decimated to ``faces`` (LOD 0), then each
further LOD is decimated from LOD 0 (not from the previous LOD, so errors do not compound).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from models.errors import InvalidInput
from models.postprocess.decimate import DecimateConfig, decimate
from models.postprocess.holes import check_holes
from models.postprocess.refine import vertex_normals
from models.postprocess.smooth import SmoothConfig, taubin_smooth
from models.structures import Mesh

#: face shares of the LODs relative to LOD 0 (100 %, 25 %, 5 %)
DEFAULT_LOD_FRACTIONS: tuple[float, ...] = (1.0, 0.25, 0.05)


@dataclass(frozen=True)
class PostprocessConfig:
    """What to do to a mesh before it is exported."""

    faces: int | None = None
    """face budget of LOD 0; None keeps the full resolution"""
    lod: bool = False
    """also build the coarser levels of ``lod_fractions``"""
    lod_fractions: tuple[float, ...] = DEFAULT_LOD_FRACTIONS
    """face share of each level relative to LOD 0; the first must be 1.0"""
    min_lod_faces: int = 64
    """no level is decimated below this many faces"""
    smooth: SmoothConfig = field(default_factory=SmoothConfig)
    """Taubin smoothing of the full-resolution mesh (iterations=0: off)"""
    decimate: DecimateConfig = field(default_factory=DecimateConfig)
    """decimation backends and acceptance checks"""


@dataclass(frozen=True)
class PostprocessResult:
    """levels: LOD 0 first, each a Mesh in the input's units and frame; report: JSON-serialisable."""

    levels: tuple[Mesh, ...]
    report: dict


def with_normals(mesh: Mesh) -> Mesh:
    """The same mesh with area-weighted vertex normals (V, 3) float32."""
    if len(mesh.faces) == 0:
        return mesh
    normals = vertex_normals(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces)).astype(np.float32)
    return Mesh(mesh.vertices, mesh.faces, normals, dict(mesh.vertex_attributes), mesh.units)


def postprocess(mesh: Mesh, config: PostprocessConfig = PostprocessConfig()) -> PostprocessResult:
    """Smooth, decimate to the face budget and build LODs of ``mesh`` (vertices (V, 3), faces (F, 3))."""
    if len(mesh.faces) == 0:
        raise InvalidInput("cannot post-process an empty mesh", code="empty_mesh")
    if config.faces is not None and config.faces < 4:
        raise InvalidInput(f"faces must be >= 4, got {config.faces}", code="invalid_option")
    fractions = config.lod_fractions if config.lod else (1.0,)
    if not fractions or fractions[0] != 1.0 or any(not (0.0 < f <= 1.0) for f in fractions):
        raise InvalidInput(
            f"lod_fractions must start at 1.0 and lie in (0, 1], got {fractions}", code="invalid_option"
        )
    input_holes = check_holes(mesh)
    smoothed, smooth_report = taubin_smooth(mesh, config.smooth)
    levels: list[Mesh] = []
    level_reports: list[dict] = []
    lod0 = smoothed
    if config.faces is not None and config.faces < len(smoothed.faces):
        t = time.perf_counter()
        lod0, rep = decimate(smoothed, config.faces, config.decimate)
        level_reports.append(
            {"level": 0, "fraction": 1.0, **rep.as_dict(), "seconds": time.perf_counter() - t}
        )
    else:
        h = check_holes(smoothed)
        level_reports.append(
            {
                "level": 0,
                "fraction": 1.0,
                "faces_in": len(smoothed.faces),
                "faces_target": len(smoothed.faces),
                "faces_out": len(smoothed.faces),
                "backend": None,
                "reached_target": True,
                "watertight_in": h.watertight,
                "watertight_out": h.watertight,
                "seconds": 0.0,
            }
        )
    levels.append(with_normals(lod0))
    for k, fraction in enumerate(fractions[1:], start=1):
        target = max(config.min_lod_faces, int(round(len(lod0.faces) * fraction)))
        t = time.perf_counter()
        level, rep = decimate(lod0, target, config.decimate)
        levels.append(with_normals(level))
        level_reports.append(
            {"level": k, "fraction": fraction, **rep.as_dict(), "seconds": time.perf_counter() - t}
        )
    report = {
        "input": {"faces": len(mesh.faces), "vertices": len(mesh.vertices), **input_holes.as_dict()},
        "smooth": smooth_report,
        "levels": level_reports,
        "watertight": all(r["watertight_out"] for r in level_reports),
    }
    return PostprocessResult(tuple(levels), report)
