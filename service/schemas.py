"""One pydantic model per public payload: ``...Create`` in, ``...Public`` out, ``...List`` pages."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator
from pydantic.fields import FieldInfo
from pydantic_core import PydanticCustomError

from models.errors import InvalidInput
from models.io.builder import normalise_unit
from models.methods import MAX_VIEWS
from models.modes import AnchorMode, CompletionMode, RefineMode, SightMode
from models.pipeline import DEFAULT_METHOD
from models.scene.options import SCENE_DEFAULTS, VECTOR_COUNTS, parse_vector, scene_options_from
from models.structures import METRES_PER_UNIT
from worker.jobs import STATUSES as JOB_STATUSES
from worker.jobs import TERMINAL
from worker.submit import DEFAULT_OUTPUTS, OUTPUTS, JobRequest

#: most Taubin iterations a job may ask for (each costs about one pass over the vertices)
MAX_SMOOTH = 100

Status = Literal["queued", "running", "succeeded", "failed", "cancelled"]


def _ts(value: float | None) -> datetime | None:
    return None if value is None else datetime.fromtimestamp(value, UTC)


class ErrorDetail(BaseModel):
    code: str = Field(examples=["job_not_found"])
    message: str = Field(examples=["no job '3f2a...'"])
    details: dict = Field(default_factory=dict)


class ErrorBody(BaseModel):
    """Every error answer has this shape."""

    error: ErrorDetail


def _split_outputs(value):
    """``"glb,stl"`` / ``["glb,stl"]`` / ``["glb", "stl"]`` -> ``["glb", "stl"]``: known names only,
    repeats dropped (order kept), empty -> None (the caller's default).
    """
    if isinstance(value, str):
        value = [value]
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        value = [part.strip().lower() for v in value for part in v.split(",") if part.strip()]
        unknown = sorted(set(value) - set(OUTPUTS))
        if unknown:
            raise ValueError(f"unknown outputs {unknown}; valid: {sorted(OUTPUTS)}")
        return list(dict.fromkeys(value)) or None
    return value


def _empty_is_unset(value):
    """An empty form field (an HTML form's blank input) means "not given"."""
    return None if isinstance(value, str) and not value.strip() else value


def _scene_vector(value, name: str):
    """``"1,2,3"`` / ``[1, 2, 3]`` / ``["1,2,3"]`` -> ``[1.0, 2.0, 3.0]`` with the count the field
    takes (``models.scene.options.VECTOR_COUNTS``); blank -> None.
    """
    if isinstance(value, list) and len(value) == 1 and isinstance(value[0], str):
        value = value[0]
    try:
        return parse_vector(value, name)
    except InvalidInput as exc:
        raise PydanticCustomError("invalid_option", "{reason}", {"reason": exc.message}) from None


def _flat_metadata(value: dict) -> dict[str, str]:
    """Metadata values as the strings they are stored as: numbers and booleans as their JSON text
    (``5``, ``true``); a nested object or list is refused (it has no one string form).
    """
    out = {}
    for key, item in value.items():
        if isinstance(item, dict | list):
            raise PydanticCustomError(
                "invalid_option",
                "metadata values must be strings, numbers or booleans; '{key}' holds a nested {kind}",
                {"key": str(key), "kind": type(item).__name__},
            )
        out[str(key)] = item if isinstance(item, str) else json.dumps(item)
    return out


def _known_unit(value: str | None) -> str | None:
    """A unit spelling as its ``METRES_PER_UNIT`` key; an unknown one is refused at submission."""
    if value is None or not str(value).strip():
        return None
    key = normalise_unit(str(value))
    if key is None:
        raise PydanticCustomError(
            "invalid_option",
            "unknown unit '{unit}'; valid: {valid}",
            {"unit": str(value), "valid": ", ".join(sorted(METRES_PER_UNIT))},
        )
    return key


_POSITIVE = dict(gt=0, allow_inf_nan=False)
#: numpy's seed sequences take any non-negative integer; 32 bits is what every caller needs
MAX_SEED = 2**32 - 1


class ReconstructCreate(BaseModel):
    """Options of ``POST /reconstruct``: plain form fields beside ``file`` (or ``upload_id``).

    The mesh options (``outputs``' mesh formats, ``faces``, ``lod``, ``smooth``, ``center``) are
    those of ``models.export.ExportOptions``, exactly as the CLI's ``--format/--faces/--lod/
    --smooth/--center``.
    """

    model_config = ConfigDict(extra="forbid")

    method: str = Field(
        DEFAULT_METHOD, examples=[DEFAULT_METHOD, "poisson"], description="a name from GET /methods"
    )
    completion: CompletionMode = CompletionMode.AUTO
    refine: RefineMode = Field(
        RefineMode.AUTO,
        description="observed: move the mesh onto the scan where the scan saw the surface; "
        "auto: observed for the learned methods, off for the classical ones",
    )
    anchor: AnchorMode = Field(
        AnchorMode.AUTO,
        description="learned methods: the scan's own field where the scan saw the surface, the "
        "network's elsewhere (auto: unless the scan is noisy), cut at the base a standing part stood "
        "on (scans with scanner poses); off: the network alone",
    )
    sight_lines: SightMode = Field(
        SightMode.AUTO,
        description="auto: where the scan has scanner poses, space a scanner looked through is kept "
        "empty by every occupancy method and clips poisson-hull; misses: also along a gridded scan's "
        "no-return directions far from every return; off: not used",
    )
    resolution: int = Field(128, ge=16, le=512, description="grid cells per axis")
    views: int | None = Field(
        None,
        ge=1,
        le=MAX_VIEWS,
        description="learned methods: test-time views averaged (each adds one decoding); "
        "unset: the method's own default",
    )
    outputs: list[str] = Field(
        default_factory=lambda: list(DEFAULT_OUTPUTS),
        examples=[["glb", "stl", "usdz", "metrics"]],
        description=(
            "comma-separated or repeated: mesh formats glb, ply, obj, stl, usdz, usd (mesh.<ext>; "
            "GLB/USD in metres, PLY/OBJ/STL in the scan's units), and completed (completed.ply), "
            "metrics (metrics.json), preview (preview.png); default glb,ply,metrics,preview"
        ),
    )
    faces: int | None = Field(
        None,
        ge=4,
        examples=[50000],
        description="face budget of mesh.<ext> (quadric decimation, watertightness kept); empty = full resolution",
    )
    lod: bool = Field(
        False,
        description=(
            "also write levels of detail mesh_lod1.<ext> (25 %) and mesh_lod2.<ext> (5 % of mesh.<ext>) "
            "in every mesh format; mesh.glb also carries them as MSFT_lod nodes"
        ),
    )
    smooth: int = Field(
        0, ge=0, le=MAX_SMOOTH, description="Taubin smoothing iterations before decimation (volume kept)"
    )
    center: bool = Field(
        False,
        description="move the bounding-box centre to the origin (recorded as center_offset) instead of the scan frame",
    )
    units: str | None = Field(
        None, examples=["mm"], description="override the file's units (m, mm, cm, in, ft, ...)"
    )
    seed: int = Field(0, ge=0, le=MAX_SEED, description="seed for every random choice")
    max_points: int | None = Field(None, ge=16)
    callback_url: str | None = Field(None, examples=["https://twin.example.com/hooks/c2r3d"])
    metadata: dict[str, str] = Field(
        default_factory=dict, examples=[{"asset_id": "PUMP-0042", "station": "S3"}]
    )
    upload_id: str | None = Field(None, description="a committed resumable upload instead of 'file'")
    # scene options (docs/scene.md), mapped by models.scene.options.scene_options_from as the CLI's flags
    crop: list[float] | None = Field(
        None,
        examples=["0,0,0,2,1,1.5"],
        description="keep an axis-aligned box x0,y0,z0,x1,y1,z1 (scan frame, units)",
    )
    crop_box: list[float] | None = Field(
        None,
        examples=["4.2,1.0,1.1,1.5,0.8,1.2,30"],
        description="keep an oriented box cx,cy,cz,hx,hy,hz[,yaw[,pitch,roll]] (half sizes, degrees); not with crop",
    )
    roi: list[float] | None = Field(None, examples=["1,2,0.5,0.8"], description="keep a ball x,y,z,r")
    mode: Literal["single", "largest", "all"] = Field(
        "single", description="single: one mesh; largest: the biggest object; all: one mesh per object"
    )
    remove_floor: bool = Field(False, description="drop the floor/table plane (RANSAC)")
    remove_walls: bool = Field(False, description="also drop large vertical planes (needs remove_floor)")
    up: list[float] | None = Field(
        None,
        examples=["+z", "0,0,1"],
        description="the scan's up direction: an axis (+z, -y, ...) or a vector x,y,z; default: from "
        "the floor, the format or the sensor frame (models.preprocess.up). Floor detection looks along "
        "it and GLB/USD outputs stand it upright",
    )
    plane_threshold: float | None = Field(
        None, **_POSITIVE, description="floor/wall inlier distance (scan units)"
    )
    max_range: float | None = Field(None, **_POSITIVE, description="drop points farther from the scanner")
    radius_outliers: float | None = Field(
        None, **_POSITIVE, description="drop points with < 4 neighbours within this radius"
    )
    statistical_outliers: float | None = Field(
        None, **_POSITIVE, description="drop statistical outliers beyond mean + ratio std"
    )
    gap: float | None = Field(
        None, **_POSITIVE, description="objects closer than this merge (scan units; auto)"
    )
    min_object_points: int = Field(200, ge=1, description="objects with fewer points are debris")
    min_object_size: float = Field(
        0.0, ge=0, allow_inf_nan=False, description="objects smaller than this (scan units) are debris"
    )
    tiling: Literal["auto", "on", "off"] = Field(
        "auto", description="tiled reconstruction (occupancy methods)"
    )
    detail: float | None = Field(
        None, **_POSITIVE, description="target cell size in scan units (tiles when needed)"
    )
    tile_cells: int = Field(64, ge=8, description="lattice cells per tile edge (a multiple of 4, >= 8)")

    @field_validator("outputs", mode="before")
    @classmethod
    def _outputs(cls, value):
        value = _split_outputs(value)
        return list(DEFAULT_OUTPUTS) if value is None else value

    @field_validator("crop", "crop_box", "roi", "up", mode="before")
    @classmethod
    def _vectors(cls, value, info):
        return _scene_vector(value, info.field_name)

    @field_validator(*SCENE_DEFAULTS)
    @classmethod
    def _scene_valid(cls, value, info):
        # the shared mapping decides, on this field and the scene fields before it, so a conflict
        # (crop with crop_box, remove_walls without remove_floor) is reported on the later field
        given = {k: info.data.get(k) for k in SCENE_DEFAULTS if k in info.data}
        try:
            scene_options_from({**given, info.field_name: value})
        except InvalidInput as exc:
            raise PydanticCustomError("invalid_option", "{reason}", {"reason": exc.message}) from None
        return value

    @field_validator(
        "faces",
        "lod",
        "smooth",
        "center",
        *(k for k in SCENE_DEFAULTS if k not in VECTOR_COUNTS),
        mode="before",
    )
    @classmethod
    def _blank_is_default(cls, value, info):
        value = _empty_is_unset(value)
        return cls.model_fields[info.field_name].default if value is None else value

    @field_validator("units", mode="before")
    @classmethod
    def _units(cls, value):
        return _known_unit(value)

    @field_validator("metadata", mode="before")
    @classmethod
    def _parse_metadata(cls, value):
        if isinstance(value, str):
            try:
                value = json.loads(value) if value.strip() else {}
            except json.JSONDecodeError as exc:
                raise ValueError("metadata must be a JSON object of strings") from exc
        if isinstance(value, dict):
            return _flat_metadata(value)
        return value

    def to_request(self) -> JobRequest:
        options = {
            "completion": self.completion,
            "resolution": self.resolution,
            "outputs": self.outputs,
            "seed": self.seed,
            "faces": self.faces,
            "lod": self.lod,
            "smooth": self.smooth,
            "center": self.center,
        }
        if self.refine != "auto":  # only when asked: plain jobs keep short rows
            options["refine"] = self.refine
        if self.views is not None:
            options["views"] = self.views
        if self.anchor != "auto":
            options["anchor"] = self.anchor
        if self.sight_lines != "auto":
            options["sight_lines"] = self.sight_lines
        if self.units:
            options["units"] = self.units
        if self.max_points:
            options["max_points"] = self.max_points
        # scene options: only those off their default, so plain jobs keep short rows
        options.update(self.scene_options())
        return JobRequest(
            method=self.method, options=options, meta=self.metadata, callback_url=self.callback_url
        )

    def scene_options(self) -> dict:
        """The scene fields that differ from their defaults (``models.scene.options.SCENE_DEFAULTS``),
        as stored on the job and given to ``scene_options_from`` by the worker.
        """
        return {k: getattr(self, k) for k, default in SCENE_DEFAULTS.items() if getattr(self, k) != default}


class _JobRestartOptions(BaseModel):
    """Body of ``POST /jobs/{id}/restart``: options to change (all optional)."""

    model_config = ConfigDict(extra="forbid")

    @field_validator("outputs", mode="before", check_fields=False)
    @classmethod
    def _outputs(cls, value):
        return _split_outputs(value)

    @field_validator(*(k for k in VECTOR_COUNTS if k in SCENE_DEFAULTS), mode="before", check_fields=False)
    @classmethod
    def _vectors(cls, value, info):
        return _scene_vector(value, info.field_name)

    def options(self) -> dict:
        """The options to change: every field given; null means "keep", except for an option whose
        /reconstruct default is unset (``faces``, ``crop``, ``roi``, ``units``, ...), where an
        explicit null sets it back to unset.
        """
        changed = self.model_dump(exclude_none=True)
        for name in self.model_fields_set:
            if getattr(self, name) is None and RESTART_UNSETTABLE.get(name, False):
                changed[name] = None
        return changed


def _optional(name: str):
    """``ReconstructCreate``'s field ``name`` as an optional restart field (same type, bounds, docs)."""
    info = ReconstructCreate.model_fields[name]
    return info.annotation | None, FieldInfo.merge_field_infos(info, default=None, default_factory=None)


#: what a restart cannot change: where the scan came from and where the job reports to
NOT_RESTARTABLE = ("upload_id", "callback_url", "metadata")

#: every /reconstruct option, optional, generated from ``ReconstructCreate`` (one declaration of
#: types, bounds and docs); the whole set is validated again with the job's other options by
#: ``ReconstructCreate`` (``service.submission``)
JobRestart = create_model(
    "JobRestart",
    __base__=_JobRestartOptions,
    __doc__=_JobRestartOptions.__doc__,
    **{name: _optional(name) for name in ReconstructCreate.model_fields if name not in NOT_RESTARTABLE},
)

#: restart fields an explicit null resets to /reconstruct's unset default
RESTART_UNSETTABLE = {
    name: name in ReconstructCreate.model_fields and ReconstructCreate.model_fields[name].default is None
    for name in JobRestart.model_fields
}


class JobError(BaseModel):
    code: str
    message: str | None = None
    details: dict = Field(default_factory=dict)


class ArtifactPublic(BaseModel):
    name: str
    size: int
    sha256: str
    media_type: str
    url: str


class JobPublic(BaseModel):
    id: str
    status: Status
    stage: str
    progress: float = Field(ge=0, le=1)
    method: str
    options: dict
    metadata: dict
    batch_id: str | None
    input: dict = Field(examples=[{"filename": "pump.ply", "format": "ply", "bytes": 123456}])
    attempts: int
    cancel_requested: bool
    error: JobError | None
    estimate: dict
    timings: dict
    metrics: dict
    artifacts: list[ArtifactPublic]
    webhook: dict | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    links: dict[str, str]

    @classmethod
    def from_row(cls, job, base: str = "") -> JobPublic:
        # only the actions the job's state allows: cancel while it can still run, restart after
        action = "restart" if job.status in TERMINAL else "cancel"
        links = {"self": f"{base}/jobs/{job.id}", action: f"{base}/jobs/{job.id}/{action}"}
        artifacts = [
            ArtifactPublic(
                name=name,
                size=a["size"],
                sha256=a["sha256"],
                media_type=a["media_type"],
                url=f"{base}/jobs/{job.id}/artifacts/{name}",
            )
            for name, a in sorted(job.artifacts.items())
        ]
        links.update({a.name: a.url for a in artifacts})
        if job.batch_id:
            links["batch"] = f"{base}/batches/{job.batch_id}"
        error = (
            JobError(code=job.error_code, message=job.error_message, details=job.error_details or {})
            if job.error_code
            else None
        )
        return cls(
            id=job.id,
            status=job.status,
            stage=job.stage,
            progress=job.progress,
            method=job.method,
            options=job.options,
            metadata=job.meta,
            batch_id=job.batch_id,
            input={
                "filename": job.input_name,
                "format": job.input_format,
                "bytes": job.input_bytes,
                "sha256": job.input_sha256,
            },
            attempts=job.attempts,
            cancel_requested=job.cancel_requested,
            error=error,
            estimate=job.estimate,
            timings=job.timings,
            metrics=job.metrics,
            artifacts=artifacts,
            webhook={"status": job.webhook_status, "attempts": job.webhook_attempts}
            if job.callback_url
            else None,
            created_at=_ts(job.created_at),
            started_at=_ts(job.started_at),
            finished_at=_ts(job.finished_at),
            links=links,
        )


class JobList(BaseModel):
    data: list[JobPublic]
    count: int
    next_cursor: str | None = Field(None, description="pass as ?cursor= for the next page")


class BatchManifestItem(ReconstructCreate):
    """One job of a JSON batch manifest: ``upload_id`` required, options as in /reconstruct."""

    upload_id: str


class BatchCreate(BaseModel):
    """JSON body of ``POST /batches`` (the manifest form); multipart uses ``files`` + shared options."""

    model_config = ConfigDict(extra="forbid")

    items: list[BatchManifestItem] = Field(min_length=1, max_length=1000)
    metadata: dict[str, str] = Field(default_factory=dict)


class EstimateInput(BaseModel):
    filename: str
    bytes: int
    format: str
    points: int = Field(description="points read (exact when parsed, estimated from the size otherwise)")
    parsed: bool = Field(description="the whole file was parsed (files up to parse_check_max_bytes)")


class EstimatePublic(BaseModel):
    """What ``POST /reconstruct`` with the same form would check and estimate; nothing is stored."""

    method: str
    input: EstimateInput
    estimate: dict = Field(
        examples=[{"memory_bytes": 734003200, "seconds": 12.5, "basis": "points and resolution"}],
        description="peak memory and run time on one worker (the cost model of docs/service.md)",
    )
    limits: dict[str, float] = Field(description="a worker's memory_bytes and seconds; beyond them: 422")


class BatchPublic(BaseModel):
    id: str
    metadata: dict
    counts: dict[str, int] = Field(
        examples=[{"queued": 2, "running": 1, "succeeded": 5, "failed": 0, "cancelled": 0}]
    )
    total: int
    jobs: list[JobPublic]
    created_at: datetime
    links: dict[str, str]


class UploadCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    filename: str = Field(examples=["hall-3.e57"])
    size: int = Field(gt=0, description="total size in bytes", examples=[4_800_000_000])


class UploadPublic(BaseModel):
    id: str
    filename: str
    size: int
    status: Literal["open", "committed"]
    received_bytes: int
    parts: list[int] = Field(description="part numbers already stored (resume after the last one)")
    part_size_limit: int
    sha256: str | None
    links: dict[str, str]


class MethodPublic(BaseModel):
    name: str
    description: str
    learned: bool
    needs_normals: bool
    options: dict = Field(description="JSON schema of the method's options")


class UnavailablePublic(BaseModel):
    method: str
    reason: str = Field(description="why it cannot run in this process (e.g. torch is not installed)")


class MethodList(BaseModel):
    data: list[MethodPublic]
    count: int
    unavailable: list[UnavailablePublic] = Field(
        default_factory=list, description="method modules that failed to load; their methods are missing"
    )


class HealthPublic(BaseModel):
    status: Literal["ok"] = "ok"


class CheckPublic(BaseModel):
    ok: bool
    detail: str = ""


class ReadyPublic(BaseModel):
    status: Literal["ready", "not_ready"]
    checks: dict[str, CheckPublic]


def batch_public(batch, job_rows: list, base: str = "") -> BatchPublic:
    """The batch with counts per status taken from the same rows it lists, so the two agree even
    while workers move jobs between the reads.
    """
    counts = dict.fromkeys(JOB_STATUSES, 0)
    for row in job_rows:
        counts[row.status] += 1
    return BatchPublic(
        id=batch.id,
        metadata=batch.meta,
        counts=counts,
        total=len(job_rows),
        jobs=[JobPublic.from_row(j, base) for j in job_rows],
        created_at=_ts(batch.created_at),
        links={"self": f"{base}/batches/{batch.id}", "jobs": f"{base}/jobs?batch_id={batch.id}"},
    )


def upload_public(upload, parts: dict[int, int], part_size_limit: int, base: str = "") -> UploadPublic:
    return UploadPublic(
        id=upload.id,
        filename=upload.filename,
        size=upload.size,
        status=upload.status,
        received_bytes=upload.size if upload.status == "committed" else sum(parts.values()),
        parts=sorted(parts),
        part_size_limit=part_size_limit,
        sha256=upload.sha256,
        links={
            "self": f"{base}/uploads/{upload.id}",
            "parts": f"{base}/uploads/{upload.id}/parts/{{n}}",
            "commit": f"{base}/uploads/{upload.id}/commit",
        },
    )
