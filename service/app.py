"""The FastAPI application factory.

``create_app(settings)`` wires settings, the artifact store, the task sender and the metrics
registry onto ``app.state``; dependencies read them from there, so a test builds an app from
its own ``Settings`` (and may pass its own ``sender``) without touching globals.
"""

from __future__ import annotations

import contextlib
import re
import time
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import Depends, FastAPI, Request
from fastapi.routing import APIRoute
from prometheus_client import CollectorRegistry, Counter, Histogram

from models.versions import c2r3d_version
from service.deps import RateLimiter, TenantDep
from service.errors import install_error_handlers
from service.health import JobStoreCollector
from service.routes import artifacts, batches, health, jobs, reconstruct, ui
from service.routes import uploads as upload_routes
from service.submission import incoming_dir
from service.uploads import MAX_JSON_BODY_BYTES, BodyLimitMiddleware, FreeSpaceGuard
from worker import uploads
from worker.db import init_db, session_scope
from worker.settings import Settings, get_settings
from worker.stores import get_store
from worker.submit import TaskSender
from worker.tenants import ReadLimiter

PART_PATH = re.compile(r"^/uploads/[^/]+/parts/\d+$")

DESCRIPTION = """Scan-to-mesh for industrial digital twins.

Submit a point cloud with `POST /reconstruct` (multipart `file` + options), poll `GET /jobs/{id}`
(or receive a webhook), download `mesh.glb` and `metrics.json` from the job's artifact links.
Errors always have the shape `{"error": {"code", "message", "details"}}`.
Authenticate with `Authorization: Bearer <key>` or `X-API-Key: <key>` (keys: `c2r3d keys create --tenant NAME`);
a server on 127.0.0.1 with no keys created needs none.
"""


def sweep_staging(folder: Path, max_age_seconds: float) -> int:
    """Delete staging files idle longer than ``max_age_seconds`` (an API killed mid-upload leaves
    its partial body there); returns how many were deleted.
    """
    if not folder.is_dir():
        return 0
    cutoff = time.time() - max_age_seconds
    removed = 0
    for path in folder.iterdir():
        with contextlib.suppress(FileNotFoundError):  # another API process may sweep the same folder
            if path.is_file() and path.stat().st_mtime < cutoff:
                path.unlink()
                removed += 1
    return removed


def read_limited(request: Request, tenant: TenantDep) -> None:
    """Counts a tenant's job and batch reads (polls) against its ``ReadLimiter`` bucket; 429 beyond it."""
    if request.method == "GET":
        request.app.state.read_limiter.take(tenant)


POLLED_ROUTERS = (jobs.router, batches.router)
"""routers whose GET calls are polls (job and batch state), limited by ``read_limited``"""

_JOB_ID = {"job_id": "$response.body#/id"}
OPENAPI_LINKS: dict[tuple[str, str, str], dict[str, tuple[str, str, dict]]] = {
    ("/reconstruct", "post", "202"): {
        "GetJob": ("/jobs/{job_id}", "get", _JOB_ID),
        "CancelJob": ("/jobs/{job_id}/cancel", "post", _JOB_ID),
        "DeleteJob": ("/jobs/{job_id}", "delete", _JOB_ID),
        "GetMesh": ("/jobs/{job_id}/artifacts/{name}", "get", {**_JOB_ID, "name": "mesh.glb"}),
    },
    ("/jobs/{job_id}", "get", "200"): {
        "CancelJob": ("/jobs/{job_id}/cancel", "post", _JOB_ID),
        "RestartJob": ("/jobs/{job_id}/restart", "post", _JOB_ID),
        "DeleteJob": ("/jobs/{job_id}", "delete", _JOB_ID),
        "GetMetrics": ("/jobs/{job_id}/artifacts/{name}", "get", {**_JOB_ID, "name": "metrics.json"}),
    },
    ("/jobs/{job_id}/cancel", "post", "200"): {
        "GetJob": ("/jobs/{job_id}", "get", _JOB_ID),
        "RestartJob": ("/jobs/{job_id}/restart", "post", _JOB_ID),
        "DeleteJob": ("/jobs/{job_id}", "delete", _JOB_ID),
    },
    ("/jobs/{job_id}/restart", "post", "202"): {
        "GetJob": ("/jobs/{job_id}", "get", _JOB_ID),
        "CancelJob": ("/jobs/{job_id}/cancel", "post", _JOB_ID),
    },
    ("/batches", "post", "202"): {
        "GetBatch": ("/batches/{batch_id}", "get", {"batch_id": "$response.body#/id"}),
        "GetFirstJob": ("/jobs/{job_id}", "get", {"job_id": "$response.body#/jobs/0/id"}),
    },
    ("/uploads", "post", "201"): {
        "GetUpload": ("/uploads/{upload_id}", "get", {"upload_id": "$response.body#/id"}),
        "CommitUpload": ("/uploads/{upload_id}/commit", "post", {"upload_id": "$response.body#/id"}),
    },
}
"""OpenAPI links (response -> the calls its id feeds): how a client, and schemathesis' stateful
tests, walk submit -> poll -> artifacts -> cancel / restart / delete"""


WRITES_WITHOUT_BODY = {("/uploads/{upload_id}/commit", "post")}
"""calls that write to disk without a request body (commit assembles the parts): they too may 507"""


def document_extras(schema: dict) -> dict:
    """Adds what the routes do not declare themselves: the links above; 429 on polled GETs; 400 (bad
    JSON), 408 and 507 on calls with a request body (raised by the framework's body parsing and by the
    body middleware, not by the route).
    """
    paths = schema["paths"]
    # keys are optional on a keyless local server and required where keys exist (service.deps):
    # declared so that Swagger's Authorize works and generated clients send the key
    schema.setdefault("components", {})["securitySchemes"] = {
        "ApiKeyHeader": {"type": "apiKey", "in": "header", "name": "X-API-Key"},
        "BearerKey": {"type": "http", "scheme": "bearer", "description": "the API key as a bearer token"},
    }
    schema["security"] = [{"ApiKeyHeader": []}, {"BearerKey": []}, {}]
    operation_ids = {(p, m): op["operationId"] for p, ops in paths.items() for m, op in ops.items()}
    for (path, method, status), links in OPENAPI_LINKS.items():
        # a renamed route drops its links rather than breaking /openapi.json (the link test catches it)
        response = paths.get(path, {}).get(method, {}).get("responses", {}).get(status)
        if response is None:
            continue
        response["links"] = {
            name: {"operationId": operation_ids[(to_path, to_method)], "parameters": parameters}
            for name, (to_path, to_method, parameters) in links.items()
            if (to_path, to_method) in operation_ids
        }
    error_ref = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}
    polled = {
        route.path for router in POLLED_ROUTERS for route in router.routes if isinstance(route, APIRoute)
    }
    for path, ops in paths.items():
        for method, op in ops.items():
            extra = [(429, "too many polls by this tenant")] if method == "get" and path in polled else []
            body = op.get("requestBody", {}).get("content", {})
            if "application/json" in body:
                extra.append((400, "the body is not valid JSON"))
            if body:
                extra.append((408, "the body stalled or trickled"))
            if body or (path, method) in WRITES_WITHOUT_BODY:
                extra.append((507, "the server's storage is full"))
            for code, description in extra:
                op["responses"].setdefault(str(code), {"description": description, "content": error_ref})
    return schema


class _LazyCelerySender:
    """Builds the Celery app on the first send (the API starts even while the broker is down)."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self._send: TaskSender | None = None

    def __call__(self, job_id: str) -> None:
        if self._send is None:
            from worker.celery_app import create_celery_app, task_sender

            self._send = task_sender(create_celery_app(self.settings), self.settings)
        self._send(job_id)


#: the HTTP methods counted by name in ``c2r3d_http_requests``; any other is counted as "other"
KNOWN_HTTP_METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})


#: upper bounds (seconds) of the request latency histogram: polls answer in milliseconds, an
#: upload of a large scan takes minutes
LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0)


class _RequestCounter:
    """Pure ASGI middleware counting responses by method, route template and status, and timing
    them in a histogram by method and route template (cumulative, so ``rate()`` and latency SLOs work).
    """

    def __init__(self, app, counter: Counter, latency: Histogram):
        self.app, self.counter, self.latency = app, counter, latency

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        status = {"code": 500}
        started = time.perf_counter()

        async def watch(message):
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, watch)
        finally:
            route = scope.get("route")
            path = getattr(route, "path", "unmatched")
            # labels from a closed set: a made-up method or path must not add a series per request
            method = scope["method"] if scope["method"] in KNOWN_HTTP_METHODS else "other"
            self.counter.labels(method, path, str(status["code"])).inc()
            self.latency.labels(method, path).observe(time.perf_counter() - started)


def create_app(settings: Settings | None = None, *, sender: TaskSender | None = None) -> FastAPI:
    """The API application for ``settings`` (default: the process's ``get_settings()``), with ``sender``
    handing job ids to the workers (default: a Celery sender built on the first send, so the API starts
    while the broker is down). At startup it brings the job store to this code's schema (``init_db``:
    ``SchemaOutdated`` when auto-migration is off and the schema is behind), then removes stale
    staging files and expired uploads.
    """
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        init_db(settings.resolved_database_url)
        sweep_staging(incoming_dir(settings), settings.staging_max_age_seconds)
        with session_scope(settings.resolved_database_url) as session:
            uploads.sweep_expired_uploads(session, app.state.store, settings.upload_expiry_seconds)
        yield

    app = FastAPI(
        title="C2R3D",
        version=c2r3d_version(),
        description=DESCRIPTION,
        lifespan=lifespan,
        # operation ids are the route functions' names (get_job, get_artifact): what generated
        # clients name their calls
        generate_unique_id_function=lambda route: route.name,
    )
    app.state.settings = settings
    app.state.store = get_store(settings.resolved_artifact_root)
    app.state.sender = sender or _LazyCelerySender(settings)
    app.state.rate_limiter = RateLimiter(settings.rate_limit_per_minute)
    app.state.bad_key_limiter = RateLimiter(settings.bad_keys_per_minute)
    app.state.read_limiter = ReadLimiter(settings.poll_rate_per_second, settings.poll_burst)
    app.state.free_space_guard = FreeSpaceGuard(settings.min_free_disk_bytes)
    registry = CollectorRegistry()
    registry.register(JobStoreCollector(settings))
    requests = Counter(
        "c2r3d_http_requests", "HTTP responses", ["method", "route", "status"], registry=registry
    )
    latency = Histogram(
        "c2r3d_http_request_duration_seconds",
        "HTTP request latency, first byte received to response sent",
        ["method", "route"],
        buckets=LATENCY_BUCKETS,
        registry=registry,
    )
    app.state.registry = registry
    install_error_handlers(app)
    for module in (reconstruct, upload_routes, jobs, batches, artifacts, health, ui):
        polled = module.router in POLLED_ROUTERS
        app.include_router(module.router, dependencies=[Depends(read_limited)] if polled else [])

    def openapi() -> dict:
        if app.openapi_schema is None:
            app.openapi_schema = document_extras(FastAPI.openapi(app))
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's documented override of a method

    def limit_for(scope) -> int:
        if PART_PATH.match(scope.get("path", "")):
            return settings.max_part_bytes
        content_type = dict(scope.get("headers") or []).get(b"content-type", b"")
        if content_type.split(b";", 1)[0].strip().lower() == b"application/json":
            # JSON bodies (manifests, options) are read whole into memory, unlike streamed files
            return min(settings.max_upload_bytes, MAX_JSON_BODY_BYTES)
        return settings.max_upload_bytes

    app.add_middleware(
        BodyLimitMiddleware,
        limit_for=limit_for,
        idle_timeout_s=settings.body_idle_timeout_seconds,
        min_bytes_per_second=settings.body_min_bytes_per_second,
    )
    app.add_middleware(_RequestCounter, counter=requests, latency=latency)
    if settings.cors_origins:
        from fastapi.middleware.cors import CORSMiddleware

        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["Authorization", "X-API-Key", "Idempotency-Key", "Content-Type", "Range"],
            expose_headers=["Location", "Retry-After", "Content-Range"],
        )
    return app
