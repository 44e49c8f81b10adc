"""The one table from error class to HTTP status, and the one JSON error shape.

Every error answer is ``{"error": {"code": str, "message": str, "details": {...}}}``: domain
errors (``C2R3DError`` and subclasses) by ``STATUS_BY_ERROR`` (most specific class wins, a few
``InvalidInput`` codes refined by ``STATUS_BY_CODE``), request validation as 422
``validation_error``, Starlette's own HTTP errors (404 route, 405) with their status. Routes
contain no status codes except the 202 on submit.
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable, Sequence
from typing import Any, TypeVar, cast

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from pydantic import ValidationError
from sqlalchemy.exc import OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from models.errors import (
    C2R3DError,
    InvalidInput,
    MethodUnavailable,
    ReconstructionFailed,
    UnknownComponent,
    WeightsUnavailable,
)
from worker.errors import (
    STORAGE_ERRNOS,
    ArtifactNotFound,
    BatchNotFound,
    ExceedsCapacity,
    ExceedsDeclaredSize,
    HostNotAllowed,
    IdempotencyConflict,
    JobNotFound,
    JobNotReady,
    JobStateConflict,
    NotReady,
    RangeNotSatisfiable,
    RateLimited,
    ServerBusy,
    Unauthorized,
    UploadNotFound,
    UploadStateConflict,
    UploadTooLarge,
)

log = logging.getLogger(__name__)


class RequestBodyTimeout(C2R3DError):
    """The client stopped sending its request body, or sends it slower than the floor (slowloris)."""

    code = "request_timeout"


class InsufficientStorage(C2R3DError):
    """The disk holding uploads is (nearly) full; the partial upload was removed."""

    code = "insufficient_storage"


STATUS_BY_ERROR: dict[type[C2R3DError], int] = {
    C2R3DError: 400,
    InvalidInput: 422,
    UnknownComponent: 422,
    ExceedsCapacity: 422,
    ReconstructionFailed: 422,
    Unauthorized: 401,
    HostNotAllowed: 403,
    JobNotFound: 404,
    BatchNotFound: 404,
    UploadNotFound: 404,
    ArtifactNotFound: 404,
    RangeNotSatisfiable: 416,
    JobNotReady: 409,
    JobStateConflict: 409,
    UploadStateConflict: 409,
    IdempotencyConflict: 409,
    UploadTooLarge: 413,
    ExceedsDeclaredSize: 413,
    RequestBodyTimeout: 408,
    RateLimited: 429,
    InsufficientStorage: 507,
    NotReady: 503,
    ServerBusy: 503,
    WeightsUnavailable: 503,
    MethodUnavailable: 503,
}

#: InvalidInput codes that mean something more specific than 422
STATUS_BY_CODE: dict[str, int] = {
    "unsupported_format": 415,
    "unrecognised_format": 415,
    "unsupported_media_type": 415,
    "too_large": 413,
    "field_too_large": 413,
    "form_too_large": 413,
    "too_many_fields": 413,
    "malformed_multipart": 400,
    "malformed_range": 400,
}

#: stable codes of Starlette's own HTTP errors (unknown route, wrong method, ...)
CODE_BY_STATUS: dict[int, str] = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    408: "request_timeout",
    405: "method_not_allowed",
    406: "not_acceptable",
    413: "upload_too_large",
    415: "unsupported_media_type",
    416: "range_not_satisfiable",
    422: "validation_error",
    429: "rate_limited",
    500: "internal_error",
    503: "not_ready",
    507: "insufficient_storage",
}


def status_for(exc: C2R3DError) -> int:
    """The HTTP status of a domain error: ``STATUS_BY_CODE`` for its code, else the entry of its most
    specific class in ``STATUS_BY_ERROR``, else 400.
    """
    if exc.code in STATUS_BY_CODE:
        return STATUS_BY_CODE[exc.code]
    for cls in type(exc).__mro__:
        if cls in STATUS_BY_ERROR:
            return STATUS_BY_ERROR[cls]
    return 400


def error_response(
    status: int, code: str, message: str, details: dict | None = None, headers: dict | None = None
) -> JSONResponse:
    """An error answer in the one JSON shape ``{"error": {"code", "message", "details"}}``."""
    body = {"error": {"code": code, "message": message, "details": details or {}}}
    return JSONResponse(body, status_code=status, headers=headers)


MAX_LISTED_ERRORS = 20
"""a 422 lists at most this many field errors (and counts them all): a form of a million unknown
fields must not get a body that names each"""
MAX_ERROR_TEXT = 300
"""characters of one error's message or location part kept in a body"""


def _clip(text: str) -> str:
    return text if len(text) <= MAX_ERROR_TEXT else text[: MAX_ERROR_TEXT - 3] + "..."


def _jsonable_errors(errors: Sequence[Any]) -> list[dict]:
    out = []
    for e in errors[:MAX_LISTED_ERRORS]:
        item = {
            "loc": [_clip(str(p)) for p in e.get("loc", ())[:8]],
            "msg": _clip(str(e.get("msg"))),
            "type": str(e.get("type")),
        }
        out.append(item)
    return out


async def _domain(request: Request, exc: C2R3DError) -> JSONResponse:
    headers = {"Retry-After": str(exc.retry_after)} if isinstance(exc, RateLimited | ServerBusy) else None
    if isinstance(exc, Unauthorized):
        headers = {"WWW-Authenticate": "Bearer"}
    if isinstance(exc, RangeNotSatisfiable):
        headers = {"Content-Range": f"bytes */{exc.size}"}
    if isinstance(exc, RequestBodyTimeout):
        headers = {"Connection": "close"}  # the rest of the body is never read: the connection must go
    return error_response(status_for(exc), exc.code, exc.message, exc.details, headers)


async def _validation(request: Request, exc: RequestValidationError | ValidationError) -> JSONResponse:
    every = exc.errors()
    errors = _jsonable_errors(every)
    if any(e["type"] == "json_invalid" for e in errors):
        # a body that is not JSON at all is a malformed request, not a field that failed validation
        return error_response(400, "bad_request", "the request body is not valid JSON", {"errors": errors})
    details: dict[str, Any] = {"errors": errors}
    if len(every) > len(errors):
        details["error_count"] = len(every)
    return error_response(422, "validation_error", "the request is invalid", details)


async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    if request.scope.get("c2r3d.body_too_large"):  # the body limit tripped inside a framework parser
        limit = request.scope["c2r3d.body_too_large"]
        return error_response(
            413, "upload_too_large", f"request body exceeds {limit} bytes", {"limit_bytes": limit}
        )
    if request.scope.get("c2r3d.body_timeout"):  # the body timeout tripped inside a framework parser
        return await _domain(request, request.scope["c2r3d.body_timeout"])
    code = CODE_BY_STATUS.get(exc.status_code, f"http_{exc.status_code}")
    message = exc.detail if isinstance(exc.detail, str) else code.replace("_", " ")
    headers = getattr(exc, "headers", None)
    if exc.status_code == 405:  # Starlette's Allow names only the first route of the path
        headers = {**(headers or {}), "Allow": ", ".join(_methods_of_path(request))}
    return error_response(exc.status_code, code, message, headers=headers)


def _methods_of_path(request: Request) -> list[str]:
    """Every method some route serves on this path (RFC 9110: a 405's Allow lists them all)."""
    methods: set[str] = set()
    for route in _leaf_routes(request.app.router.routes):
        match, _ = route.matches(request.scope)
        if match != Match.NONE and getattr(route, "methods", None):
            methods |= set(route.methods)
    return sorted(methods)


def _leaf_routes(routes):
    # FastAPI >= 0.16x keeps an included router as one entry whose routes are its original router's
    for route in routes:
        inner = getattr(route, "original_router", None)
        if inner is not None:
            yield from _leaf_routes(inner.routes)
        else:
            yield route


async def _database(request: Request, exc: Exception) -> JSONResponse:
    # the job store is down or locked: a retry later can succeed, so 503 with Retry-After, not 500
    log.warning("job store unavailable on %s %s: %s", request.method, request.url.path, exc)
    return error_response(
        503,
        "database_unavailable",
        "the job store is unavailable; retry later",
        headers={"Retry-After": str(DATABASE_RETRY_AFTER_S)},
    )


DATABASE_RETRY_AFTER_S = 5
"""Retry-After of ``database_unavailable`` (seconds)"""


async def _os_error(request: Request, exc: OSError) -> JSONResponse:
    if exc.errno in STORAGE_ERRNOS:
        log.warning("disk full on %s %s: %s", request.method, request.url.path, exc)
        return await _domain(
            request, InsufficientStorage("the server's storage is full or read-only; retry later")
        )
    return await _unexpected(request, exc)


async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error on %s %s", request.method, request.url.path)
    return error_response(500, "internal_error", "internal error; see the server log")


_E = TypeVar("_E", bound=Exception)


def _add_handler(
    app: FastAPI, exc_class: type[_E], handler: Callable[[Request, _E], Awaitable[JSONResponse]]
) -> None:
    # Starlette calls a handler only with instances of the class it is registered for, which its
    # signature (a handler of any Exception) cannot say
    app.add_exception_handler(exc_class, cast(Callable[[Request, Exception], Awaitable[Response]], handler))


def install_error_handlers(app: FastAPI) -> None:
    """Register the handlers that answer every error in the one JSON shape: domain errors by
    ``STATUS_BY_ERROR``, validation as 422, Starlette's HTTP errors with their status, the job
    store unavailable as 503, a full disk as 507 and anything else as 500.
    """
    _add_handler(app, C2R3DError, _domain)
    _add_handler(app, RequestValidationError, _validation)
    _add_handler(app, ValidationError, _validation)
    _add_handler(app, StarletteHTTPException, _http)
    _add_handler(app, OperationalError, _database)
    _add_handler(app, OSError, _os_error)
    _add_handler(app, Exception, _unexpected)
