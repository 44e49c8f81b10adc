"""Submission calls: POST /reconstruct, POST /estimate and POST /batches (uploads: ``service.routes.uploads``)."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from starlette.concurrency import run_in_threadpool

from models.registry import METHODS
from service import submission
from service.deps import SenderDep, SessionDep, SettingsDep, StoreDep, SubmitterDep
from service.routes.common import IdempotencyKey, errors
from service.schemas import (
    BatchCreate,
    BatchPublic,
    EstimatePublic,
    JobPublic,
    ReconstructCreate,
    batch_public,
    inlined_schema,
)
from service.uploads import parse_multipart
from worker import jobs

router = APIRouter()


_OPTION_SCHEMA = inlined_schema(ReconstructCreate.model_json_schema())
# the registry's names as an enum, so generated clients and Swagger offer the valid methods
_OPTION_SCHEMA["properties"]["method"]["enum"] = list(METHODS)
MULTIPART_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {
                        "file": {
                            "type": "string",
                            "format": "binary",
                            "description": "the scan (PLY, E57, LAS/LAZ, ...)",
                        },
                        "reference": {
                            "type": "string",
                            "format": "binary",
                            "description": "optional mesh to evaluate against",
                        },
                        **{k: v for k, v in _OPTION_SCHEMA["properties"].items() if k != "metadata"},
                        "metadata": {
                            "type": "string",
                            "description": "JSON object of strings",
                            "example": '{"asset_id": "PUMP-0042", "station": "S3"}',
                        },
                    },
                },
                "encoding": {"file": {"contentType": "application/octet-stream"}},
            }
        },
    },
}
BATCH_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {
                        "files": {"type": "array", "items": {"type": "string", "format": "binary"}},
                        # every job of the batch gets the same options as one POST /reconstruct
                        **{
                            k: v
                            for k, v in _OPTION_SCHEMA["properties"].items()
                            if k not in ("metadata", "upload_id")
                        },
                        "batch_metadata": {"type": "string", "example": '{"shift": "2026-12-12-late"}'},
                    },
                }
            },
            "application/json": {
                "schema": inlined_schema(BatchCreate.model_json_schema()),
                "example": {
                    "items": [
                        {"upload_id": "9c1d...", "method": "poisson"},
                        {
                            "upload_id": "7e02...",
                            "method": "poisson",
                            "outputs": ["glb", "usdz"],
                            "lod": True,
                        },
                    ],
                    "metadata": {"shift": "late"},
                },
            },
        },
    },
}


@router.post(
    "/reconstruct",
    status_code=202,
    response_model=JobPublic,
    tags=["jobs"],
    openapi_extra=MULTIPART_BODY,
    responses=errors(400, 401, 404, 409, 413, 415, 422, 429, 503),
)
async def reconstruct(
    request: Request,
    response: Response,
    settings: SettingsDep,
    session: SessionDep,
    store: StoreDep,
    send: SenderDep,
    tenant: SubmitterDep,
    idempotency_key: IdempotencyKey = None,
) -> JobPublic:
    """Submit one scan (``curl -F file=@scan.ply -F method=poisson http://host/reconstruct``).

    Digital-twin outputs: ``-F outputs=glb,stl,usdz -F lod=true -F faces=50000`` writes
    ``mesh.glb``, ``mesh.stl``, ``mesh.usdz`` (at most 50 000 faces) and ``mesh_lod1.*`` (25 %),
    ``mesh_lod2.*`` (5 %); ``smooth=N`` Taubin iterations, ``center=true`` drops the scan frame.

    Scenes (docs/scene.md): ``-F crop_box=4.2,1,1.1,1.5,0.8,1.2,30 -F mode=all -F remove_floor=true``
    adds ``objects/NN/mesh.<ext>`` and ``scene.glb``; ``-F detail=0.002`` tiles a large part.
    """
    form = await parse_multipart(request, submission.incoming_dir(settings), max_files=2)
    try:
        job = await run_in_threadpool(
            submission.job_from_form,
            form,
            session=session,
            store=store,
            send=send,
            settings=settings,
            tenant=tenant,
            idempotency_key=idempotency_key,
        )
    finally:
        form.cleanup()
    response.headers["Location"] = f"/jobs/{job.id}"
    return JobPublic.from_row(job)


@router.post(
    "/estimate",
    response_model=EstimatePublic,
    tags=["jobs"],
    openapi_extra=MULTIPART_BODY,
    responses=errors(400, 401, 404, 409, 413, 415, 422, 429, 503),
)
async def estimate(
    request: Request, settings: SettingsDep, session: SessionDep, store: StoreDep, tenant: SubmitterDep
) -> EstimatePublic:
    """The same form as ``/reconstruct``: the same checks (4xx for what it would refuse) and the
    job's estimated memory and time, without storing the file or creating a job.
    """
    form = await parse_multipart(request, submission.incoming_dir(settings), max_files=2)
    try:
        return await run_in_threadpool(
            submission.estimate_from_form,
            form,
            session=session,
            store=store,
            settings=settings,
            tenant=tenant,
        )
    finally:
        form.cleanup()


@router.post(
    "/batches",
    status_code=202,
    response_model=BatchPublic,
    tags=["batches"],
    openapi_extra=BATCH_BODY,
    responses=errors(400, 401, 404, 409, 413, 415, 422, 429, 503),
)
async def create_batch(
    request: Request,
    response: Response,
    settings: SettingsDep,
    session: SessionDep,
    store: StoreDep,
    send: SenderDep,
    tenant: SubmitterDep,
    idempotency_key: IdempotencyKey = None,
) -> BatchPublic:
    """Many scans at once: multipart ``files`` + shared options, or a JSON manifest of committed uploads."""
    if request.headers.get("content-type", "").startswith("application/json"):
        body = BatchCreate.model_validate_json(await request.body())
        batch = await run_in_threadpool(
            submission.batch_from_manifest,
            body,
            session=session,
            store=store,
            send=send,
            settings=settings,
            tenant=tenant,
            idempotency_key=idempotency_key,
        )
    else:
        form = await parse_multipart(request, submission.incoming_dir(settings))
        try:
            batch = await run_in_threadpool(
                submission.batch_from_form,
                form,
                session=session,
                store=store,
                send=send,
                settings=settings,
                tenant=tenant,
                idempotency_key=idempotency_key,
            )
        finally:
            form.cleanup()
    response.headers["Location"] = f"/batches/{batch.id}"
    return batch_public(batch, jobs.batch_jobs(session, batch.id))
