"""Job calls: get, list, cancel, restart, delete."""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from service import submission
from service.deps import SenderDep, SessionDep, SettingsDep, StoreDep, SubmitterDep, TenantDep
from service.routes.common import errors
from service.schemas import JobList, JobPublic, JobRestart, Status
from worker import jobs, submit
from worker.artifacts import job_prefix

router = APIRouter(tags=["jobs"])


#: metadata filter keys: what a JSON path can hold without quoting on every store
FILTER_KEY = re.compile(r"[A-Za-z0-9_.\-]{1,64}")


def _meta_filters(values: list[str]) -> dict[str, str]:
    from models.errors import InvalidInput

    out = {}
    for item in values:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise InvalidInput(f"metadata filter {item!r} must be key:value", code="invalid_filter")
        if not FILTER_KEY.fullmatch(key):
            raise InvalidInput(
                f"metadata filter key {key!r} must be 1-64 letters, digits, '_', '.' or '-'",
                code="invalid_filter",
            )
        out[key] = value
    return out


@router.get("/jobs", response_model=JobList, responses=errors(401, 422))
def list_jobs(
    session: SessionDep,
    tenant: TenantDep,
    status: Status | None = None,
    batch_id: str | None = None,
    metadata: Annotated[
        list[str], Query(description="key:value, repeatable", examples=["asset_id:PUMP-0042"])
    ] = [],  # noqa: B006
    limit: Annotated[int, Query(ge=1, le=200)] = 50,
    cursor: str | None = None,
) -> JobList:
    """This tenant's jobs, newest first, filtered; follow ``next_cursor`` for the next page."""
    rows, next_cursor = jobs.list_jobs(
        session,
        tenant,
        status=status,
        batch_id=batch_id,
        meta=_meta_filters(metadata),
        limit=limit,
        cursor=cursor,
    )
    return JobList(data=[JobPublic.from_row(j) for j in rows], count=len(rows), next_cursor=next_cursor)


@router.get("/jobs/{job_id}", response_model=JobPublic, responses=errors(401, 404))
def get_job(job_id: str, session: SessionDep, tenant: TenantDep) -> JobPublic:
    """Status, stage, progress, error, metrics and artifact links of one job."""
    return JobPublic.from_row(jobs.get_job(session, tenant, job_id))


@router.post("/jobs/{job_id}/cancel", response_model=JobPublic, responses=errors(401, 404, 409))
def cancel_job(job_id: str, session: SessionDep, tenant: TenantDep) -> JobPublic:
    """A queued job is cancelled at once; a running one stops at its next stage boundary."""
    return JobPublic.from_row(jobs.request_cancel(session, tenant, job_id))


@router.post(
    "/jobs/{job_id}/restart",
    status_code=202,
    response_model=JobPublic,
    responses=errors(401, 404, 409, 422, 503),
)
async def restart_job(
    job_id: str,
    session: SessionDep,
    store: StoreDep,
    settings: SettingsDep,
    send: SenderDep,
    tenant: SubmitterDep,
    body: JobRestart | None = None,
) -> JobPublic:
    """Run a finished, failed or cancelled job again, optionally with changed options (any of
    /reconstruct's, scene options included, validated as /reconstruct validates them).
    """
    job = await run_in_threadpool(
        submission.restart_from_body,
        job_id,
        body,
        session=session,
        store=store,
        settings=settings,
        tenant=tenant,
    )
    await run_in_threadpool(submit.send_all, session, send, [job.id])
    return JobPublic.from_row(job)


@router.delete("/jobs/{job_id}", status_code=204, response_class=Response, responses=errors(401, 404))
def delete_job(
    job_id: str, request: Request, session: SessionDep, store: StoreDep, tenant: TenantDep
) -> None:
    """Delete the job, its input and its artifacts (a running attempt is discarded)."""
    job = jobs.delete_job(session, tenant, job_id)
    store.delete_prefix(job_prefix(job.id))
    store.delete_prefix(f"inputs/{job.id}")
