"""``export_artifacts``: post-process a reconstructed mesh and write every requested format.

Artifact names: ``mesh.<ext>`` is LOD 0 (the face budget, or full resolution); with
``lod=True`` each coarser level is also written as ``mesh_lod<k>.<ext>`` in every requested
format, and ``mesh.glb`` additionally embeds the coarser levels as ``MSFT_lod`` nodes, ``mesh.usd`` and
``mesh.usdz`` as the variants of a ``lod`` variant set.

Units: GLB and USD/USDZ in metres (scaled exactly from the scan's unit, recorded as
``original_units``); PLY, OBJ and STL in the scan's own units. Frame: the scan's, unless
``center=True``, which subtracts the bounding-box centre (recorded as ``center_offset`` in
the scan's units: ``scan = exported_in_scan_units + center_offset``). GLB and USD add one root
rotation that stands the scan's up direction on the viewer's up axis (``ExportOptions.up``,
recorded as ``up`` with its inverse); vertices stay in the scan's frame beneath it.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated

import numpy as np

from models.errors import InvalidInput, UnknownComponent
from models.export.frame import DEFAULT_FRAME, UpFrame
from models.export.gltf import write_glb
from models.export.metadata import GENERATOR, check_user_metadata, json_safe
from models.export.obj_stl import write_obj, write_stl
from models.export.ply import write_ply
from models.export.units import scale_to_metres
from models.export.usd import write_usd, write_usdz
from models.options import INTERNAL, Bounds, check_options
from models.postprocess import DEFAULT_LOD_FRACTIONS, PostprocessConfig, SmoothConfig, postprocess
from models.structures import METRES_PER_UNIT, Mesh

WriteFn = Callable[..., None]


@dataclass(frozen=True)
class Exporter:
    """One output format."""

    write: WriteFn
    """``write(mesh, path, metadata, *, lower_levels=())``"""
    extension: str
    """file extension without the dot"""
    metres: bool
    """the format is in metres (the mesh is scaled); otherwise it keeps the scan's units"""
    media_type: str
    """IANA media type, for HTTP responses"""
    oriented: bool = False
    """the format has a scene graph that takes the up rotation (``write(..., frame=UpFrame)``);
    the others keep the scan's frame as it is"""
    embeds_lods: bool = False
    """the main file also carries the coarser levels (GLB ``MSFT_lod`` nodes, a USD variant set)"""


#: most Taubin iterations an export takes (each costs about one pass over the vertices)
MAX_SMOOTH = 100

#: output format name -> exporter
EXPORTERS: dict[str, Exporter] = {
    "glb": Exporter(
        write_glb, "glb", metres=True, media_type="model/gltf-binary", oriented=True, embeds_lods=True
    ),
    "ply": Exporter(write_ply, "ply", metres=False, media_type="application/x-ply"),
    "obj": Exporter(write_obj, "obj", metres=False, media_type="model/obj"),
    "stl": Exporter(write_stl, "stl", metres=False, media_type="model/stl"),
    "usdz": Exporter(
        write_usdz, "usdz", metres=True, media_type="model/vnd.usdz+zip", oriented=True, embeds_lods=True
    ),
    "usd": Exporter(
        write_usd, "usd", metres=True, media_type="model/vnd.usd", oriented=True, embeds_lods=True
    ),
}


def media_type(artifact_name: str) -> str:
    """Media type of an artifact name such as ``mesh_lod1.usdz`` (by its extension)."""
    extension = artifact_name.rsplit(".", 1)[-1]
    for exporter in EXPORTERS.values():
        if exporter.extension == extension:
            return exporter.media_type
    raise UnknownComponent("artifact extension", extension, [e.extension for e in EXPORTERS.values()])


@dataclass(frozen=True)
class ExportOptions:
    """What the caller (pipeline, CLI, service) asks of the exported artifacts."""

    formats: tuple[str, ...] = ("glb", "ply")
    """keys of ``EXPORTERS``; the service's ``outputs=[glb,ply,usdz,stl,obj]``"""
    faces: Annotated[int, Bounds(ge=4)] | None = None
    """face budget of the main mesh (quadric decimation, watertightness kept); unset: full resolution"""
    lod: bool = False
    """also write levels of detail (25 % and 5 % of the main mesh's faces) in every mesh format;
    a GLB also carries them as MSFT_lod nodes, a USD as a variant set"""
    smooth: Annotated[int, Bounds(ge=0, le=MAX_SMOOTH)] = 0
    """Taubin smoothing iterations before decimation (volume kept); 0: off"""
    center: bool = False
    """move the bounding-box centre to the origin (recorded as center_offset) instead of keeping
    the scan frame"""
    lod_fractions: tuple[float, ...] = field(default=DEFAULT_LOD_FRACTIONS, metadata=INTERNAL)
    """face share of each level relative to LOD 0 (100 %, 25 %, 5 %)"""
    up: UpFrame = DEFAULT_FRAME
    """the scan's up direction (``models.preprocess.up.infer_up``): GLB and USD stand it on the
    viewer's up axis with one root rotation; PLY, OBJ and STL keep the scan's frame"""

    def __post_init__(self) -> None:
        object.__setattr__(self, "formats", tuple(self.formats))
        object.__setattr__(self, "lod_fractions", tuple(self.lod_fractions))
        check_options(self)


@dataclass(frozen=True)
class ExportResult:
    """artifacts: name -> path; report: JSON-serialisable (post-processing, units, sizes, seconds)."""

    artifacts: dict[str, Path]
    report: dict = field(default_factory=dict)


def validate_options(options: ExportOptions) -> None:
    """Raise UnknownComponent for an unknown format, InvalidInput(code="invalid_option") otherwise."""
    if not options.formats:
        raise InvalidInput("at least one output format is needed", code="invalid_option")
    for name in options.formats:
        if name not in EXPORTERS:
            raise UnknownComponent("output format", name, list(EXPORTERS))
    if len(set(options.formats)) != len(options.formats):
        raise InvalidInput(f"output formats repeat: {list(options.formats)}", code="invalid_option")


def _atomic_write(
    exporter: Exporter, mesh: Mesh, path: Path, metadata: dict, lower: Sequence[Mesh], frame: UpFrame
) -> None:
    # write beside the target and rename, so a reader never sees half a file
    # the extension stays last: usd-core picks the layer format from it
    tmp = path.with_name(f".tmp{os.getpid()}-{path.name}")
    try:
        exporter.write(
            mesh, tmp, metadata, lower_levels=lower, **({"frame": frame} if exporter.oriented else {})
        )
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def export(
    mesh: Mesh, out_dir: Path, options: ExportOptions = ExportOptions(), metadata: dict | None = None
) -> ExportResult:
    """Post-process ``mesh`` (vertices (V, 3) in ``mesh.units``, the scan's frame) and write its artifacts.

    ``metadata`` (source, metrics, method, model_version, ...) is embedded in every file that
    can hold it; the report says what post-processing did, including whether every level is
    watertight, and is embedded too (key ``postprocess``).
    """
    validate_options(options)
    user = check_user_metadata(metadata)
    if mesh.units not in METRES_PER_UNIT:
        raise InvalidInput(
            f"unknown mesh units {mesh.units!r}",
            code="invalid_option",
            details={"valid": sorted(METRES_PER_UNIT)},
        )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    offset = np.zeros(3)
    if options.center and len(mesh.vertices):
        offset = (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0)) / 2.0
        mesh = replace(mesh, vertices=np.asarray(mesh.vertices, dtype=np.float64) - offset)
    config = PostprocessConfig(
        faces=options.faces,
        lod=options.lod,
        lod_fractions=options.lod_fractions,
        smooth=SmoothConfig(iterations=options.smooth),
    )
    result = postprocess(mesh, config)
    t_post = time.perf_counter() - t0
    levels = result.levels
    metres_levels = [scale_to_metres(level)[0] for level in levels]
    factor = METRES_PER_UNIT[mesh.units]
    post_summary = json_safe(
        {
            "watertight": result.report["watertight"],
            "smooth_iterations": options.smooth,
            "levels": [
                {
                    k: r.get(k)
                    for k in (
                        "level",
                        "fraction",
                        "faces_out",
                        "faces_target",
                        "backend",
                        "reached_target",
                        "watertight_out",
                        "volume_change",
                    )
                }
                for r in result.report["levels"]
            ],
        }
    )
    artifacts: dict[str, Path] = {}
    sizes: dict[str, int] = {}
    write_seconds: dict[str, float] = {}
    for fmt in options.formats:
        exporter = EXPORTERS[fmt]
        chosen = metres_levels if exporter.metres else list(levels)
        for k, level in enumerate(chosen):
            name = f"mesh.{exporter.extension}" if k == 0 else f"mesh_lod{k}.{exporter.extension}"
            file_meta = {
                "generator": GENERATOR,
                **user,
                "units": "m" if exporter.metres else mesh.units,
                "original_units": mesh.units,
                "scale_to_metres": 1.0 if exporter.metres else factor,
                "frame": "centered" if options.center else "scan",
                "center_offset": json_safe(offset),
                "up": options.up.to_dict(),
                "lod": {
                    "level": k,
                    "levels": len(levels),
                    "fraction": options.lod_fractions[k] if options.lod else 1.0,
                    "faces": int(len(level.faces)),
                    "vertices": int(len(level.vertices)),
                },
                "postprocess": post_summary,
            }
            lower = chosen[1:] if (k == 0 and exporter.embeds_lods) else ()
            path = out_dir / name
            t = time.perf_counter()
            _atomic_write(exporter, level, path, file_meta, lower, options.up)
            write_seconds[name] = time.perf_counter() - t
            artifacts[name] = path
            sizes[name] = path.stat().st_size
    report = json_safe(
        {
            **result.report,
            "units": {"original": mesh.units, "scale_to_metres": factor},
            "frame": "centered" if options.center else "scan",
            "center_offset": offset,
            "bytes": sizes,
            "seconds": {"postprocess": t_post, "write": write_seconds, "total": time.perf_counter() - t0},
        }
    )
    return ExportResult(artifacts, report)


def export_result(
    result, out_dir: Path | str, options: ExportOptions | None = None, metadata: dict | None = None
) -> ExportResult:
    """A ``reconstruct`` result (``models.pipeline.ReconstructionResult``) -> its artifacts, as the
    CLI and the workers write them: stood on the job's up (``result.up``) unless ``options`` names
    another, with the job's method and metrics embedded (``metadata`` adds to them).
    """
    options = ExportOptions() if options is None else options
    if options.up == DEFAULT_FRAME:
        options = replace(options, up=result.up)
    embedded = {"method": result.metrics.get("method"), "metrics": result.metrics, **(metadata or {})}
    return export(result.mesh, Path(out_dir), options, embedded)


def export_artifacts(
    mesh: Mesh,
    out_dir: Path,
    *,
    formats: Sequence[str] = ("glb", "ply"),
    faces: int | None = None,
    lod: bool = False,
    smooth: int = 0,
    metadata: dict | None = None,
    center: bool = False,
) -> dict[str, Path]:
    """Keyword form of ``export``; returns artifact name -> path (``mesh.glb``, ``mesh_lod1.glb``, ...)."""
    options = ExportOptions(formats=tuple(formats), faces=faces, lod=lod, smooth=smooth, center=center)
    return export(mesh, out_dir, options, metadata).artifacts
