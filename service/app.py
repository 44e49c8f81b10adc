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

from fastapi import FastAPI
from prometheus_client import CollectorRegistry, Counter

from service.deps import RateLimiter
from service.errors import install_error_handlers
from service.health import JobStoreCollector
from service.routes import artifacts, batches, health, jobs, reconstruct, ui
from service.submission import incoming_dir
from service.uploads import BodyLimitMiddleware
from worker.artifacts import get_store
from worker.db import init_db
from worker.settings import Settings, get_settings
from worker.submit import TaskSender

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
    its partial body there); returns how many were deleted."""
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


class _LazyCelerySender:
    """Builds the Celery app on the first send (the API starts even while the broker is down)."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self._send = None

    def __call__(self, job_id: str) -> None:
        if self._send is None:
            from worker.celery_app import create_celery_app, task_sender

            self._send = task_sender(create_celery_app(self.settings), self.settings)
        self._send(job_id)


class _RequestCounter:
    """Pure ASGI middleware counting responses by method, route template and status."""

    def __init__(self, app, counter: Counter):
        self.app, self.counter = app, counter

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        status = {"code": 500}

        async def watch(message):
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, watch)
        finally:
            route = scope.get("route")
            path = getattr(route, "path", "unmatched")
            self.counter.labels(scope["method"], path, str(status["code"])).inc()


def create_app(settings: Settings | None = None, *, sender: TaskSender | None = None) -> FastAPI:
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        init_db(settings.resolved_database_url)
        sweep_staging(incoming_dir(settings), settings.staging_max_age_seconds)
        yield

    app = FastAPI(title="C2R3D", version="0.1.0", description=DESCRIPTION, lifespan=lifespan)
    app.state.settings = settings
    app.state.store = get_store(settings.resolved_artifact_root)
    app.state.sender = sender or _LazyCelerySender(settings)
    app.state.rate_limiter = RateLimiter(settings.rate_limit_per_minute)
    app.state.bad_key_limiter = RateLimiter(settings.bad_keys_per_minute)
    registry = CollectorRegistry()
    registry.register(JobStoreCollector(settings))
    requests = Counter(
        "c2r3d_http_requests", "HTTP responses", ["method", "route", "status"], registry=registry
    )
    app.state.registry = registry
    install_error_handlers(app)
    for module in (reconstruct, jobs, batches, artifacts, health, ui):
        app.include_router(module.router)

    def limit_for(scope) -> int:
        return (
            settings.max_part_bytes if PART_PATH.match(scope.get("path", "")) else settings.max_upload_bytes
        )

    app.add_middleware(BodyLimitMiddleware, limit_for=limit_for)
    app.add_middleware(_RequestCounter, counter=requests)
    return app
