"""Mesh post-processing before export: Taubin smoothing, quadric decimation, LODs, hole checks."""

from models.postprocess.decimate import (
    DECIMATORS,
    DecimateConfig,
    DecimationReport,
    Decimator,
    decimate,
    transfer_vertex_attributes,
)
from models.postprocess.holes import HoleReport, check_holes, fill_simple_holes
from models.postprocess.lod import (
    DEFAULT_LOD_FRACTIONS,
    PostprocessConfig,
    PostprocessResult,
    postprocess,
    with_normals,
)
from models.postprocess.refine import RefineConfig, refine_to_observed
from models.postprocess.smooth import SmoothConfig, taubin_smooth

__all__ = [
    "DECIMATORS",
    "DEFAULT_LOD_FRACTIONS",
    "DecimateConfig",
    "DecimationReport",
    "Decimator",
    "HoleReport",
    "PostprocessConfig",
    "PostprocessResult",
    "RefineConfig",
    "SmoothConfig",
    "check_holes",
    "decimate",
    "fill_simple_holes",
    "postprocess",
    "refine_to_observed",
    "taubin_smooth",
    "transfer_vertex_attributes",
    "with_normals",
]
