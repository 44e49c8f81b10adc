"""The resumable upload: create, send parts, commit (then submit with ``upload_id``), inspect, delete."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response

from service.deps import SessionDep, SettingsDep, StoreDep, TenantDep
from service.routes.common import errors
from service.schemas import UploadCreate, UploadPublic, upload_public
from service.uploads import receive_raw
from worker import jobs, uploads

router = APIRouter(prefix="/uploads", tags=["uploads"])


@router.post(
    "",
    status_code=201,
    response_model=UploadPublic,
    responses=errors(401, 413, 422, 429),
)
def create_upload(
    body: UploadCreate, settings: SettingsDep, session: SessionDep, store: StoreDep, tenant: TenantDep
) -> UploadPublic:
    """Start a resumable upload for a scan of several GB."""
    uploads.check_size(body.size, settings.max_resumable_bytes)
    uploads.sweep_expired_uploads(session, store, settings.upload_expiry_seconds)
    uploads.check_open_quota(session, tenant, settings.max_open_uploads)
    upload = jobs.create_upload(session, tenant, body.filename, body.size)
    return upload_public(upload, {}, settings.max_part_bytes)


@router.put(
    "/{upload_id}/parts/{number}",
    response_model=UploadPublic,
    openapi_extra={
        "requestBody": {
            "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}
        }
    },
    responses=errors(401, 404, 409, 413, 422),
)
async def put_part(
    upload_id: str,
    number: int,
    request: Request,
    settings: SettingsDep,
    session: SessionDep,
    store: StoreDep,
    tenant: TenantDep,
) -> UploadPublic:
    """Store part ``number`` (1-based, raw body); sending a part again replaces it."""
    upload = jobs.get_upload(session, tenant, upload_id)
    uploads.check_part(upload, number)
    declared = request.headers.get("content-length", "")
    if declared.isdigit():  # refuse before the body is read when its length is declared
        uploads.check_part_fits(store, upload, number, int(declared))
    # received beside the parts under a hidden name, kept only when it fits (a chunked body
    # declares no length)
    target = store.local_path(uploads.part_key(upload_id, number))
    staged = target.with_name(f".{target.name}.incoming")
    try:
        received, _ = await receive_raw(request, staged)
        uploads.check_part_fits(store, upload, number, received)
        staged.replace(target)
    finally:
        staged.unlink(missing_ok=True)
    return upload_public(upload, uploads.parts_of(store, upload_id), settings.max_part_bytes)


@router.delete(
    "/{upload_id}",
    status_code=204,
    response_class=Response,
    responses=errors(401, 404, 409),
)
def delete_upload(upload_id: str, session: SessionDep, store: StoreDep, tenant: TenantDep) -> Response:
    """Remove an upload with its parts or its assembled file (409 ``upload_in_use`` while a job reads it)."""
    uploads.delete_upload(session, store, jobs.get_upload(session, tenant, upload_id))
    return Response(status_code=204)


@router.get("/{upload_id}", response_model=UploadPublic, responses=errors(401, 404))
def get_upload(
    upload_id: str, settings: SettingsDep, session: SessionDep, store: StoreDep, tenant: TenantDep
) -> UploadPublic:
    """Which parts are stored (resume by sending the others)."""
    upload = jobs.get_upload(session, tenant, upload_id)
    return upload_public(upload, uploads.parts_of(store, upload_id), settings.max_part_bytes)


@router.post(
    "/{upload_id}/commit",
    response_model=UploadPublic,
    responses=errors(401, 404, 409),
)
def commit_upload(
    upload_id: str, settings: SettingsDep, session: SessionDep, store: StoreDep, tenant: TenantDep
) -> UploadPublic:
    """Assemble the parts; then submit with ``upload_id`` on /reconstruct or in a batch manifest."""
    upload = uploads.commit_upload(session, store, jobs.get_upload(session, tenant, upload_id))
    return upload_public(upload, {}, settings.max_part_bytes)
