"""One pydantic model per public payload: ``...Create`` in, ``...Public`` out, ``...List`` pages."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from enum import StrEnum
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, create_model, field_validator
from pydantic.fields import FieldInfo
from pydantic_core import PydanticCustomError

from models.errors import InvalidInput
from models.io.builder import normalise_unit
from models.options import Bounds, OptionField, option_fields
from models.pipeline import OPTION_GROUPS
from models.scene.options import SCENE_DEFAULTS, VECTOR_COUNTS, parse_vector, scene_options_from
from models.structures import METRES_PER_UNIT
from worker.jobs import STATUSES as JOB_STATUSES
from worker.jobs import TERMINAL, storable
from worker.submit import DEFAULT_OUTPUTS, OUTPUTS, JobRequest

Status = Literal["queued", "running", "succeeded", "failed", "cancelled"]


#: pydantic's ``create_model``, untyped: its overloads cannot type a field table built at runtime
_model_from_fields: Any = create_model


def _ts(value: float | None) -> datetime | None:
    return None if value is None else datetime.fromtimestamp(value, UTC)


class ErrorDetail(BaseModel):
    """What went wrong: a stable machine-readable ``code``, a sentence for people, and context."""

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


def _storable(value: str) -> str:
    """``value`` if the job store can hold it: PostgreSQL's text refuses NUL characters."""
    if not storable(value):
        raise PydanticCustomError("invalid_option", "text fields cannot contain NUL characters")
    return value


#: a string the job store keeps (a URL, an id, a metadata key or value)
StoredText = Annotated[str, AfterValidator(_storable)]


def printable_name(value: str) -> str:
    """A file name's printable characters: a name is shown and read for its extension, and control
    characters (NUL among them, which the job store cannot hold) carry nothing of either.
    """
    return "".join(ch for ch in value if ch.isprintable())


#: a client's file name, as stored: its printable characters (as a multipart file name's)
FileName = Annotated[str, AfterValidator(printable_name)]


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


#: the reconstruction's options as the service offers them, each declared once in ``models``
#: (``models.options``): the method's name and the method options (``models.registry``), the
#: pipeline's, the export's and the scene's; ``ReconstructCreate`` has one field per option
FORM_OPTIONS: tuple[OptionField, ...] = tuple(
    option for group in OPTION_GROUPS.values() for option in group if option.service
)

#: the options every job row records, given or not (the others only when they differ from
#: their default, so plain jobs keep short rows)
ALWAYS_STORED = ("completion", "resolution", "seed", "faces", "lod", "smooth", "center")


def _form_field(option: OptionField) -> tuple[Any, Any]:
    """An option as a pydantic field: its type, default, bounds and help text. A vector is a list
    of numbers (``"x,y,z"`` in a form); an option whose default is not None takes no null (an
    empty or null value means its default).
    """
    if option.vector is not None:
        annotation: Any = list[float] | None
    else:
        annotation = option.kind | None if option.nullable and option.default is None else option.kind
    bounds = option.bounds or Bounds()
    return annotation, Field(
        option.default,
        description=option.help,
        ge=bounds.ge,
        le=bounds.le,
        gt=bounds.gt,
        allow_inf_nan=False if option.kind is float else None,
        examples=[option.default.value, *option.choices[1:2]] if option.choices else None,
    )


class _ReconstructFields(BaseModel):
    """The fields of ``POST /reconstruct`` that belong to the service (where the scan comes from,
    what the job writes and whom it tells) and the parsing of form values for every field.
    """

    model_config = ConfigDict(extra="forbid")

    outputs: list[str] = Field(
        default_factory=lambda: list(DEFAULT_OUTPUTS),
        examples=[["glb", "stl", "usdz", "metrics"]],
        description=(
            "comma-separated or repeated: mesh formats glb, ply, obj, stl, usdz, usd (mesh.<ext>; "
            "GLB/USD in metres, PLY/OBJ/STL in the scan's units), and completed (completed.ply), "
            "metrics (metrics.json), preview (preview.png); default glb,ply,metrics,preview"
        ),
    )
    units: str | None = Field(
        None, examples=["mm"], description="override the file's units (m, mm, cm, in, ft, ...)"
    )
    callback_url: StoredText | None = Field(None, examples=["https://twin.example.com/hooks/c2r3d"])
    metadata: dict[StoredText, StoredText] = Field(
        default_factory=dict, examples=[{"asset_id": "PUMP-0042", "station": "S3"}]
    )
    upload_id: StoredText | None = Field(None, description="a committed resumable upload instead of 'file'")

    @field_validator("outputs", mode="before")
    @classmethod
    def _outputs(cls, value):
        value = _split_outputs(value)
        return list(DEFAULT_OUTPUTS) if value is None else value

    @field_validator(*VECTOR_COUNTS, mode="before", check_fields=False)
    @classmethod
    def _vectors(cls, value, info):
        return _scene_vector(value, info.field_name)

    @field_validator(*SCENE_DEFAULTS, check_fields=False)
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

    @field_validator(*(o.name for o in FORM_OPTIONS if o.vector is None), mode="before", check_fields=False)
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
        """The job these options describe: its method, the options its row stores (``outputs``,
        ``ALWAYS_STORED``, and every other option that differs from its default), metadata and
        callback.
        """
        options: dict[str, Any] = {"outputs": self.outputs}
        for option in FORM_OPTIONS[1:]:
            value = getattr(self, option.name)
            if option.name in ALWAYS_STORED or value != option.default:
                options[option.name] = value.value if isinstance(value, StrEnum) else value
        if self.units:
            options["units"] = self.units
        return JobRequest(
            method=dict(self)["method"], options=options, meta=self.metadata, callback_url=self.callback_url
        )


def _reconstruct_create() -> type[_ReconstructFields]:
    return _model_from_fields(
        "ReconstructCreate",
        __base__=_ReconstructFields,
        __doc__="""Options of ``POST /reconstruct``: plain form fields beside ``file`` (or ``upload_id``).

    The reconstruction's options (method, method options, pipeline, export and scene options) are
    generated from their declarations in ``models`` (``FORM_OPTIONS``), the same ones the CLI's
    flags come from.
    """,
        **{option.name: _form_field(option) for option in FORM_OPTIONS},
    )


def inlined_schema(schema: dict) -> dict:
    """A model's JSON schema with its ``$defs`` references replaced by the definitions: the
    schema sits inside the OpenAPI document, where ``#/$defs/...`` would not resolve.
    """
    defs = schema.get("$defs", {})

    def resolve(node):
        if isinstance(node, dict):
            ref = node.get("$ref", "")
            if ref.startswith("#/$defs/"):
                rest = {k: v for k, v in node.items() if k != "$ref"}
                return {**resolve(defs[ref.removeprefix("#/$defs/")]), **resolve(rest)}
            return {k: resolve(v) for k, v in node.items() if k != "$defs"}
        if isinstance(node, list):
            return [resolve(v) for v in node]
        return node

    return resolve(schema)


def method_options_schema(options: type) -> dict:
    """The JSON schema of a method's options class (``MethodSpec.options``): the options a
    caller may set for that method, as ``ReconstructCreate`` fields with the same types, bounds
    and help; the method-independent options are ``ReconstructCreate``'s own.
    """
    fields = {o.name: _form_field(o) for o in option_fields(options) if o.service}
    model = _model_from_fields(f"{options.__name__}Public", __doc__=options.__doc__, **fields)
    return inlined_schema(model.model_json_schema())


if TYPE_CHECKING:
    ReconstructCreate = _ReconstructFields
else:
    ReconstructCreate = _reconstruct_create()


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
    assert info.annotation is not None  # every field of a generated model has its type
    return info.annotation | None, FieldInfo.merge_field_infos(info, default=None, default_factory=None)


#: what a restart cannot change: where the scan came from and where the job reports to
NOT_RESTARTABLE = ("upload_id", "callback_url", "metadata")

#: every /reconstruct option, optional, generated from ``ReconstructCreate`` (one declaration of
#: types, bounds and docs); the whole set is validated again with the job's other options by
#: ``ReconstructCreate`` (``service.submission``)
if TYPE_CHECKING:
    JobRestart = _JobRestartOptions
else:
    JobRestart = _model_from_fields(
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
    """Why a job failed: the error code (``models.errors`` / the worker's table) and its message."""

    code: str
    message: str | None = None
    details: dict = Field(default_factory=dict)


class ArtifactPublic(BaseModel):
    """One file a job wrote: its name, size in bytes, media type and download link."""

    name: str
    size: int
    sha256: str
    media_type: str
    url: str


class JobPublic(BaseModel):
    """A job as clients see it: state, progress, options, error, artifacts and the links to act on
    it.
    """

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
        """The public view of job row ``job``, with links under ``base`` (the request's root
        URL).
        """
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
            created_at=datetime.fromtimestamp(job.created_at, UTC),
            started_at=_ts(job.started_at),
            finished_at=_ts(job.finished_at),
            links=links,
        )


class JobList(BaseModel):
    """A page of jobs, newest first, and the cursor of the next page."""

    data: list[JobPublic]
    count: int
    next_cursor: str | None = Field(None, description="pass as ?cursor= for the next page")


class BatchManifestItem(ReconstructCreate):
    """One job of a JSON batch manifest: ``upload_id`` required, options as in /reconstruct."""

    upload_id: StoredText


class BatchCreate(BaseModel):
    """JSON body of ``POST /batches`` (the manifest form); multipart uses ``files`` + shared options."""

    model_config = ConfigDict(extra="forbid")

    items: list[BatchManifestItem] = Field(min_length=1, max_length=1000)
    metadata: dict[StoredText, StoredText] = Field(default_factory=dict)


class EstimateInput(BaseModel):
    """The scan an estimate is for: its file name, size in bytes, format and points (read, or
    estimated from the size).
    """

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
    """A batch as clients see it: its jobs and how many are in each state."""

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
    """Body of ``POST /uploads``: the file a resumable upload will receive, in parts."""

    model_config = ConfigDict(extra="forbid")

    filename: FileName = Field(examples=["hall-3.e57"])
    size: int = Field(gt=0, description="total size in bytes", examples=[4_800_000_000])


class UploadPublic(BaseModel):
    """A resumable upload: the parts received so far, the part size limit and its links."""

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
    """A reconstruction method and the JSON schema of the options it takes."""

    name: str
    description: str
    learned: bool
    needs_normals: bool
    options: dict = Field(description="JSON schema of the method's options")


class UnavailablePublic(BaseModel):
    """A registered method this process cannot run, and why."""

    method: str
    reason: str = Field(description="why it cannot run in this process (e.g. torch is not installed)")


class MethodList(BaseModel):
    """The methods this deployment offers, and those it cannot run."""

    data: list[MethodPublic]
    count: int
    default: str = Field(description="the method a request without one runs (the web page pre-selects it)")
    unavailable: list[UnavailablePublic] = Field(
        default_factory=list, description="method modules that failed to load; their methods are missing"
    )


class HealthPublic(BaseModel):
    """The process answers (liveness; ``/readyz`` checks its dependencies)."""

    status: Literal["ok"] = "ok"


class CheckPublic(BaseModel):
    """One readiness check: whether it passed and what it found."""

    ok: bool
    detail: str = ""


class ReadyPublic(BaseModel):
    """Readiness: every dependency's check (database, broker, storage, weights)."""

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
        created_at=datetime.fromtimestamp(batch.created_at, UTC),
        links={"self": f"{base}/batches/{batch.id}", "jobs": f"{base}/jobs?batch_id={batch.id}"},
    )


def upload_public(upload, parts: dict[int, int], part_size_limit: int, base: str = "") -> UploadPublic:
    """The public view of upload row ``upload`` with its received ``parts`` (number -> bytes)."""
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


class MetricsWarning(BaseModel):
    """One thing a user should read before trusting a mesh (``thin_shell``, ``up_assumed``, ...)."""

    code: str
    message: str


class MetricsReferenceSummary(BaseModel):
    """The reference scores of a job that had a reference (unit cube of the reference)."""

    iou: float | None
    chamfer_l1: float
    fscore_at_1pct: float | None = Field(alias="fscore@0.01")
    volume_ratio: float | None = Field(description="enclosed volume over the reference's (winding numbers)")
    genus_error: int | None


class MetricsSummary(BaseModel):
    """The block at the top of every metrics.json."""

    method: str
    watertight: bool
    genus: int | None = Field(description="None unless the mesh is one closed surface")
    volume: float | None = Field(description="in the scan's units cubed; None for an open mesh")
    units: str
    shell_thickness_relative: float | None = Field(
        description="median distance from the surface inwards to the next surface, over the longest extent"
    )
    observed_surface_share: float | None
    up: str | list[float] | None
    up_source: str | None
    reference: MetricsReferenceSummary | None = None
    warnings: list[MetricsWarning]


class MetricsDocument(BaseModel):
    """A job's metrics.json (artifact ``metrics.json``; the CLI's ``--metrics``): the summary, then
    the sections every reconstruction writes. Sections not named here may be added; the named ones
    are always present.
    """

    model_config = ConfigDict(extra="allow")

    summary: MetricsSummary
    method: str
    method_choice: dict = Field(
        description="requested, used and why (an open 2.5-D scan runs another method)"
    )
    units: str
    mesh: dict = Field(description="topology, area, volume (models.metrics.quality.mesh_quality)")
    solidity: dict = Field(description="volume, genus, shell thickness, warnings (models.metrics.solidity)")
    up: dict = Field(description="the up vector, its axis, source and both matrices")
    timings: dict = Field(description="seconds per stage")
    run: dict = Field(description="c2r3d version, UTC time, the weights' SHA-256")


class JobMetricsDocument(BaseModel):
    """A service job's ``metrics.json`` artifact: the summary first, the job, then the pipeline's
    metrics (``MetricsDocument``, what the CLI's ``--metrics`` writes) and the export report.
    """

    model_config = ConfigDict(extra="allow")

    summary: MetricsSummary
    job_id: str
    method: str
    options: dict
    input: str | None
    metrics: MetricsDocument
    timings: dict
    export: dict
    artifacts: list[str]
