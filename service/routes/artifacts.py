"""Artifact download: streamed from the store, strong ETag (the file's SHA-256), Range requests."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from fastapi.responses import FileResponse

from service.deps import SessionDep, StoreDep, TenantDep
from service.routes.common import errors
from worker import jobs
from worker.errors import ArtifactNotFound, JobNotReady

router = APIRouter(tags=["artifacts"])


def artifact_of(job: jobs.Job, name: str) -> dict:
    if job.status != jobs.SUCCEEDED:
        raise JobNotReady(job.id, job.status)
    if name not in job.artifacts:
        raise ArtifactNotFound(job.id, name, list(job.artifacts))
    return job.artifacts[name]


def file_response(request: Request, path, etag: str, media_type: str, filename: str) -> Response:
    """FileResponse (streams, answers Range with 206) plus conditional GET on the ETag."""
    if etag in [t.strip() for t in request.headers.get("if-none-match", "").split(",")]:
        return Response(status_code=304, headers={"ETag": etag})
    return FileResponse(
        path,
        media_type=media_type,
        filename=filename,
        content_disposition_type="attachment",
        headers={"ETag": etag, "Accept-Ranges": "bytes", "Cache-Control": "private, max-age=86400"},
    )


@router.get(
    "/jobs/{job_id}/artifacts/{name}",
    response_class=FileResponse,
    responses={
        200: {"content": {"model/gltf-binary": {}, "application/json": {}}},
        206: {"description": "partial content (Range)"},
        304: {"description": "not modified"},
        **errors(401, 404, 409, 416),
    },
)
def get_artifact(
    job_id: str, name: str, request: Request, session: SessionDep, store: StoreDep, tenant: TenantDep
) -> Response:
    """``mesh.glb``, ``mesh.ply``, ``completed.ply`` or ``metrics.json`` of a succeeded job."""
    artifact = artifact_of(jobs.get_job(session, tenant, job_id), name)
    return file_response(
        request, store.local_path(artifact["key"]), f'"{artifact["sha256"]}"', artifact["media_type"], name
    )
