"""Liveness, readiness, Prometheus metrics and the method list."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.deps import OperatorDep, SettingsDep, StoreDep
from service.health import readiness
from service.routes.common import errors
from service.schemas import (
    CheckPublic,
    HealthPublic,
    JobMetricsDocument,
    MethodList,
    MethodPublic,
    MetricsDocument,
    ReadyPublic,
    UnavailablePublic,
    method_options_schema,
)
from worker.errors import NotReady

router = APIRouter(tags=["operations"])


@router.get("/healthz", response_model=HealthPublic)
def healthz() -> HealthPublic:
    """The process is alive (no dependency is checked)."""
    return HealthPublic()


@router.get("/readyz", response_model=ReadyPublic, responses=errors(503))
def readyz(settings: SettingsDep, store: StoreDep) -> ReadyPublic:
    """Database, broker, storage and model weights; 503 with the failing checks when not ready."""
    checks = readiness(settings, store)
    if not all(ok for ok, _ in checks.values()):
        failing = {name: detail for name, (ok, detail) in checks.items() if not ok}
        raise NotReady("not ready: " + ", ".join(failing), details={"checks": failing})
    return ReadyPublic(
        status="ready", checks={k: CheckPublic(ok=ok, detail=d) for k, (ok, d) in checks.items()}
    )


@router.get(
    "/metrics",
    response_class=Response,
    dependencies=[OperatorDep],
    responses={200: {"content": {CONTENT_TYPE_LATEST: {}}}, **errors(401, 403)},
)
def metrics(request: Request) -> Response:
    """Prometheus text format: jobs by state, queue depth, stage seconds, HTTP requests (all
    tenants together, so operator only: the bearer ``metrics_token``, or key-less local access).
    """
    return Response(generate_latest(request.app.state.registry), media_type=CONTENT_TYPE_LATEST)


@router.get("/schemas/metrics.json", response_model=dict)
def metrics_schema() -> dict:
    """The JSON Schema of a job's ``metrics.json`` artifact (docs/schemas/job-metrics.schema.json)."""
    return JobMetricsDocument.model_json_schema(by_alias=True)


@router.get("/schemas/pipeline-metrics.json", response_model=dict)
def pipeline_metrics_schema() -> dict:
    """The JSON Schema of the CLI's ``--metrics`` file, the artifact's ``metrics`` section
    (docs/schemas/metrics.schema.json).
    """
    return MetricsDocument.model_json_schema(by_alias=True)


@router.get("/methods", response_model=MethodList)
def methods() -> MethodList:
    """The reconstruction methods this deployment offers, with their option schemas."""
    from models.pipeline import DEFAULT_METHOD, available_methods, unavailable_methods

    data = [
        MethodPublic(
            name=m.name,
            description=m.description,
            learned=m.learned,
            needs_normals=m.needs_normals,
            options=method_options_schema(m.options),
        )
        for m in available_methods()
    ]
    missing = [UnavailablePublic(**m) for m in unavailable_methods()]
    return MethodList(data=data, count=len(data), default=DEFAULT_METHOD, unavailable=missing)
