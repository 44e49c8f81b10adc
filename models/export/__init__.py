"""Artifact exporters: GLB (LOD nodes, extras), PLY (vertex attributes), OBJ, STL, USD/USDZ."""

from models.export.artifacts import (
    EXPORTERS,
    Exporter,
    ExportOptions,
    ExportResult,
    export,
    export_artifacts,
    export_result,
    media_type,
    validate_options,
)
from models.export.metadata import RESERVED_KEYS, json_safe
from models.export.units import LENGTH_ATTRIBUTES, scale_to_metres

__all__ = [
    "EXPORTERS",
    "LENGTH_ATTRIBUTES",
    "RESERVED_KEYS",
    "ExportOptions",
    "ExportResult",
    "Exporter",
    "export",
    "export_artifacts",
    "export_result",
    "json_safe",
    "media_type",
    "scale_to_metres",
    "validate_options",
]
