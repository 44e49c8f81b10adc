"""Batch status."""

from __future__ import annotations

from fastapi import APIRouter

from service.deps import SessionDep, TenantDep
from service.routes.common import errors
from service.schemas import BatchPublic, batch_public
from worker import jobs

router = APIRouter(tags=["batches"])


@router.get("/batches/{batch_id}", response_model=BatchPublic, responses=errors(401, 404))
def get_batch(batch_id: str, session: SessionDep, tenant: TenantDep) -> BatchPublic:
    """Counts per status and the batch's jobs."""
    batch = jobs.get_batch(session, tenant, batch_id)
    return batch_public(batch, jobs.batch_jobs(session, batch.id))
