"""FastAPI dependencies: settings, DB session, artifact store, task sender, tenant, rate limit.

Everything is built from the settings held by the app (``create_app(settings)``), never at import.
"""

from __future__ import annotations

import collections
import hmac
import threading
import time
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from worker import tenants
from worker.artifacts import ArtifactStore
from worker.db import session_scope
from worker.errors import HostNotAllowed, RateLimited, Unauthorized
from worker.settings import Settings
from worker.submit import TaskSender

LOOPBACK = frozenset({"127.0.0.1", "::1", "localhost"})


def get_settings(request: Request) -> Settings:
    """The settings the app was built with (``create_app(settings)``)."""
    return request.app.state.settings


SettingsDep = Annotated[Settings, Depends(get_settings)]


def get_session(settings: SettingsDep) -> Iterator[Session]:
    """A job-store session for one route call: committed (or rolled back) when the route returns,
    before its answer is sent.
    """
    with session_scope(settings.resolved_database_url) as session:
        yield session


# "function" scope: with the default request scope the commit would run after the answer went
# out, so a client acting on a 201 at once could find nothing, and a failed commit would have
# been answered as a success
SessionDep = Annotated[Session, Depends(get_session, scope="function")]


def get_store(request: Request) -> ArtifactStore:
    """The app's artifact store."""
    return request.app.state.store


StoreDep = Annotated[ArtifactStore, Depends(get_store)]


def get_sender(request: Request) -> TaskSender:
    """The app's task sender, which hands a job id to the workers."""
    return request.app.state.sender


SenderDep = Annotated[TaskSender, Depends(get_sender)]


def _presented_key(request: Request) -> str | None:
    auth = request.headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip() or None
    return request.headers.get("x-api-key") or None


def _keyless_allowed(request: Request, settings: Settings, session: Session) -> bool:
    """Whether a request without a key is admitted (``get_tenant``'s rule)."""
    required = settings.api_keys_required
    if required is None:
        host = request.client.host if request.client else ""
        required = host not in LOOPBACK or tenants.any_keys(session)
        if not required:
            check_loopback_host(request, settings.loopback_hosts)
    return not required


def get_tenant(request: Request, settings: SettingsDep, session: SessionDep) -> str:
    """The caller's tenant: from its API key, or the local tenant for key-less loopback use.

    Without a key a request is accepted only when ``api_keys_required`` is False, or when it is
    None (default), the client is on loopback and no key exists yet (the quickstart). Behind a
    reverse proxy on the same host every client looks like loopback: create a key (any key
    switches key-less access off) or set ``C2R3D_API_KEYS_REQUIRED=true``.
    """
    key = _presented_key(request)
    if key is not None:
        tenant = tenants.tenant_for_key(session, key)
        if tenant is None:
            # guessing keys: past the limit a client address gets 429 (Retry-After) instead of 401
            request.app.state.bad_key_limiter.hit(request.client.host if request.client else "")
            raise Unauthorized("unknown or revoked API key")
        return tenant
    if not _keyless_allowed(request, settings, session):
        raise Unauthorized("an API key is required: 'Authorization: Bearer <key>' or 'X-API-Key: <key>'")
    return settings.local_tenant


def require_operator(request: Request, settings: SettingsDep, session: SessionDep) -> None:
    """Admit the operator only: the bearer ``metrics_token`` when it is set, otherwise a client
    that key-less access admits. A tenant's API key is never enough.
    """
    if settings.metrics_token:
        presented = _presented_key(request) or ""
        if not hmac.compare_digest(presented.encode(), settings.metrics_token.encode()):
            raise Unauthorized(
                "this call needs the operator's token: 'Authorization: Bearer <metrics_token>'"
            )
        return
    if not _keyless_allowed(request, settings, session):
        raise Unauthorized("operator only: set C2R3D_METRICS_TOKEN and present it as a bearer token")


OperatorDep = Depends(require_operator)


def request_host(request: Request) -> str:
    """The Host header's name without port or IPv6 brackets, lower-case."""
    host = request.headers.get("host", "").strip().lower()
    if host.startswith("["):
        return host[1 : host.find("]")] if "]" in host else host[1:]
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def check_loopback_host(request: Request, allowed: list[str]) -> None:
    """``HostNotAllowed`` unless the request names one of the ``allowed`` hosts."""
    host = request_host(request)
    if host not in {h.lower() for h in allowed}:
        raise HostNotAllowed(host, allowed)


TenantDep = Annotated[str, Depends(get_tenant)]


class RateLimiter:
    """Sliding one-minute window per tenant, in this API process (several API processes each count alone)."""

    def __init__(self, per_minute: int):
        self.per_minute = per_minute
        self._hits: dict[str, collections.deque] = collections.defaultdict(collections.deque)
        self._lock = threading.Lock()

    def hit(self, tenant: str) -> None:
        """Count one submission of ``tenant``; raises ``RateLimited`` (with ``retry_after``, the seconds
        until the oldest submission in the window leaves it) when ``per_minute`` are already in the last
        minute.
        """
        now = time.monotonic()
        with self._lock:
            hits = self._hits[tenant]
            while hits and hits[0] <= now - 60:
                hits.popleft()
            if len(hits) >= self.per_minute:
                retry = max(1, int(hits[0] + 60 - now) + 1)
                raise RateLimited(f"more than {self.per_minute} submissions per minute", retry_after=retry)
            hits.append(now)


def rate_limited_tenant(request: Request, tenant: TenantDep) -> str:
    """The caller's tenant (``get_tenant``), counted by the submission rate limiter: raises
    ``RateLimited`` past ``rate_limit_per_minute`` submissions.
    """
    request.app.state.rate_limiter.hit(tenant)
    return tenant


SubmitterDep = Annotated[str, Depends(rate_limited_tenant)]
"""the tenant of a POST that creates work (counted by the rate limiter)"""
