"""One pydantic model per public payload: ``...Create`` in, ``...Public`` out, ``...List`` pages."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from models.pipeline import DEFAULT_METHOD
from worker.submit import OUTPUTS, JobRequest

#: outputs written when the caller names none: small and fast (no LOD, no USD)
DEFAULT_OUTPUTS = ("glb", "ply", "metrics", "preview")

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
    repeats dropped (order kept), empty -> None (the caller's default)."""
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
    completion: Literal["auto", "on", "off"] = "auto"
    resolution: int = Field(128, ge=16, le=512, description="grid cells per axis")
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
    units: str | None = Field(None, examples=["mm"], description="override the file's units")
    seed: int = 0
    max_points: int | None = Field(None, ge=16)
    callback_url: str | None = Field(None, examples=["https://twin.example.com/hooks/c2r3d"])
    metadata: dict[str, str] = Field(
        default_factory=dict, examples=[{"asset_id": "PUMP-0042", "station": "S3"}]
    )
    upload_id: str | None = Field(None, description="a committed resumable upload instead of 'file'")

    @field_validator("outputs", mode="before")
    @classmethod
    def _outputs(cls, value):
        value = _split_outputs(value)
        return list(DEFAULT_OUTPUTS) if value is None else value

    @field_validator("faces", "lod", "smooth", "center", mode="before")
    @classmethod
    def _blank_is_default(cls, value, info):
        value = _empty_is_unset(value)
        return cls.model_fields[info.field_name].default if value is None else value

    @field_validator("metadata", mode="before")
    @classmethod
    def _parse_metadata(cls, value):
        if isinstance(value, str):
            try:
                value = json.loads(value) if value.strip() else {}
            except json.JSONDecodeError as exc:
                raise ValueError("metadata must be a JSON object of strings") from exc
        if isinstance(value, dict):
            return {str(k): str(v) for k, v in value.items()}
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
        if self.units:
            options["units"] = self.units
        if self.max_points:
            options["max_points"] = self.max_points
        return JobRequest(
            method=self.method, options=options, meta=self.metadata, callback_url=self.callback_url
        )


class JobRestart(BaseModel):
    """Body of ``POST /jobs/{id}/restart``: options to change (all optional)."""

    model_config = ConfigDict(extra="forbid")

    method: str | None = None
    completion: Literal["auto", "on", "off"] | None = None
    resolution: int | None = Field(None, ge=16, le=512)
    seed: int | None = None
    outputs: list[str] | None = Field(None, examples=[["glb", "usdz", "metrics"]])
    faces: int | None = Field(None, ge=4, description="a new face budget; null = full resolution")
    lod: bool | None = None
    smooth: int | None = Field(None, ge=0, le=MAX_SMOOTH)
    center: bool | None = None

    @field_validator("outputs", mode="before")
    @classmethod
    def _outputs(cls, value):
        return _split_outputs(value)

    def options(self) -> dict:
        """The options to change: every field given, except that only ``faces`` may be set to null
        (back to full resolution); the other nulls mean "keep"."""
        changed = self.model_dump(exclude_none=True)
        if "faces" in self.model_fields_set:
            changed["faces"] = self.faces
        return changed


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
        links = {"self": f"{base}/jobs/{job.id}", "cancel": f"{base}/jobs/{job.id}/cancel"}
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


class MethodList(BaseModel):
    data: list[MethodPublic]
    count: int


class HealthPublic(BaseModel):
    status: Literal["ok"] = "ok"


class CheckPublic(BaseModel):
    ok: bool
    detail: str = ""


class ReadyPublic(BaseModel):
    status: Literal["ready", "not_ready"]
    checks: dict[str, CheckPublic]


def batch_public(batch, job_rows: list, counts: dict[str, int], base: str = "") -> BatchPublic:
    return BatchPublic(
        id=batch.id,
        metadata=batch.meta,
        counts=counts,
        total=sum(counts.values()),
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
