"""Streaming uploads under a byte limit.

``BodyLimitMiddleware`` counts request-body bytes *as they arrive* and answers 413 as soon as the
limit is crossed (or at once when ``Content-Length`` already says so), so an oversized body is
never spooled to disk. ``parse_multipart`` streams ``multipart/form-data`` straight into files
under ``<data_dir>/incoming`` (hashing as it goes) instead of FastAPI's ``UploadFile``, which
spools the whole body before the handler runs. ``receive_raw`` does the same for a raw body
(resumable-upload parts).

The same middleware times bodies out (uvicorn has none, Kludex/uvicorn#157): a body that sends
nothing for ``body_idle_timeout_seconds``, or averages less than ``body_min_bytes_per_second`` once
it has streamed that long, is answered 408 and its connection closed, so a slowloris client cannot
hold a connection and a staging file forever. ``FreeSpaceGuard`` refuses an upload with 507 when
the disk would keep less than ``min_free_disk_bytes`` free, checked before the first byte (from
``Content-Length``) and again as bytes arrive; a write failing with ENOSPC is the same 507.
"""

from __future__ import annotations

import asyncio
import hashlib
import os
import shutil
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import Request

from models.errors import InvalidInput
from service.errors import InsufficientStorage, RequestBodyTimeout, error_response
from service.schemas import printable_name
from worker.errors import STORAGE_ERRNOS, UploadTooLarge
from worker.submit import StagedFile

if TYPE_CHECKING:
    from python_multipart.multipart import MultipartCallbacks

MAX_FIELD_BYTES = 64 * 1024
"""a non-file form field larger than this is refused (options and metadata are small)"""
MAX_FIELDS = 256
"""non-file fields one form may hold (a request names a few dozen options at most)"""
MAX_FIELDS_TOTAL_BYTES = 1024 * 1024
"""bytes of all non-file fields of one form together"""
MAX_PART_HEADER_BYTES = 16 * 1024
"""bytes of one part's headers"""
MAX_JSON_BODY_BYTES = 4 * 1024**2
"""a JSON request body (a batch manifest of 1000 items is a few hundred kB) is refused 413 beyond this"""


FREE_SPACE_CHECK_BYTES = 1024 * 1024
"""an upload re-checks the free space after each this many bytes written (one statvfs per MiB)"""


class FreeSpaceGuard:
    """Refuses writes that would leave less than ``floor_bytes`` free on the disk holding a path."""

    def __init__(self, floor_bytes: int, free_bytes: Callable[[Path], int] | None = None):
        self.floor_bytes = floor_bytes
        self.free_bytes = free_bytes or (lambda path: shutil.disk_usage(path).free)
        """(path) -> free bytes of its disk; a test passes a quota instead"""

    def check(self, path: Path, incoming_bytes: int = 0) -> None:
        """Raises ``InsufficientStorage`` when writing ``incoming_bytes`` more would leave less than
        ``floor_bytes`` free on the disk holding ``path``.
        """
        free = self.free_bytes(path)
        if free - incoming_bytes < self.floor_bytes:
            raise InsufficientStorage(
                "the server's storage is full or read-only; retry later",
                details={"free_bytes": max(0, free), "needed_bytes": incoming_bytes},
            )


class _GuardedWriter:
    """A staging file that re-checks the free space as it grows and turns ENOSPC into a 507."""

    def __init__(self, handle, path: Path, guard: FreeSpaceGuard | None):
        self.handle, self.path, self.guard = handle, path, guard
        self._unchecked = 0

    def write(self, chunk: bytes) -> None:
        self._unchecked += len(chunk)
        if self.guard is not None and self._unchecked >= FREE_SPACE_CHECK_BYTES:
            self._unchecked = 0
            self.guard.check(self.path.parent)
        try:
            self.handle.write(chunk)
        except OSError as exc:
            if exc.errno in STORAGE_ERRNOS:
                raise InsufficientStorage("the server's storage is full or read-only; retry later") from exc
            raise


def _guard_of(request: Request) -> FreeSpaceGuard | None:
    return getattr(request.app.state, "free_space_guard", None)


def _check_declared_length(request: Request, folder: Path) -> None:
    guard, declared = _guard_of(request), request.headers.get("content-length", "")
    if guard is not None:
        guard.check(folder, int(declared) if declared.isdigit() else 0)


class BodyLimitMiddleware:
    """Pure ASGI middleware: 413 before the body is on disk, 408 for a stalled or trickling body."""

    def __init__(self, app, limit_for, idle_timeout_s: float = 30.0, min_bytes_per_second: float = 0.0):
        self.app = app
        self.limit_for = limit_for
        """(scope) -> byte limit of this request's body"""
        self.idle_timeout_s = idle_timeout_s
        self.min_bytes_per_second = min_bytes_per_second

    async def __call__(self, scope, receive, send):
        """The ASGI entry: answers 413 before any byte is read when the declared length is over the
        request's limit, and wraps ``receive`` so that a body growing past the limit (413), sending
        nothing for ``idle_timeout_s`` or averaging under ``min_bytes_per_second`` (408) is refused
        while it arrives, as long as no response has started.
        """
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit = self.limit_for(scope)
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            response = error_response(
                413,
                "upload_too_large",
                f"request body exceeds {limit} bytes",
                {"limit_bytes": limit, "content_length": int(declared)},
            )
            return await response(scope, receive, send)
        received = 0
        started = False
        body_done = False
        first_read: float | None = None

        async def counting_receive():
            nonlocal received, body_done, first_read
            if body_done:  # after the body, receive() only waits for a disconnect: no timeout
                return await receive()
            first_read = first_read if first_read is not None else time.monotonic()
            try:
                async with asyncio.timeout(self.idle_timeout_s):
                    message = await receive()
            except TimeoutError:
                reason = f"sent nothing for {self.idle_timeout_s:g} s"
                raise self._timed_out(scope, received, reason) from None
            if message["type"] != "http.request":
                return message
            received += len(message.get("body", b""))
            body_done = not message.get("more_body", False)
            if received > limit:
                scope["c2r3d.body_too_large"] = limit
                raise UploadTooLarge(limit)
            elapsed = time.monotonic() - first_read
            if (
                not body_done
                and elapsed > self.idle_timeout_s
                and received < self.min_bytes_per_second * elapsed
            ):
                reason = f"averaged under {self.min_bytes_per_second:g} bytes/s"
                raise self._timed_out(scope, received, reason)
            return message

        async def tracking_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counting_receive, tracking_send)
        except UploadTooLarge as exc:
            if started:
                raise
            response = error_response(413, exc.code, exc.message, exc.details)
            await response(scope, receive, send)
        except RequestBodyTimeout as exc:
            if started:
                raise
            response = error_response(408, exc.code, exc.message, exc.details, {"Connection": "close"})
            await response(scope, receive, send)

    @staticmethod
    def _timed_out(scope, received: int, reason: str) -> RequestBodyTimeout:
        exc = RequestBodyTimeout(
            f"the request body {reason}; send it faster or resume it in parts",
            details={"received_bytes": received},
        )
        scope["c2r3d.body_timeout"] = exc  # read by the error handler when a framework parser wraps it
        return exc


@dataclass
class ParsedForm:
    """A parsed multipart form: field values and staged files by field name, in the order sent."""

    fields: dict[str, list[str]] = field(default_factory=dict)
    files: dict[str, list[StagedFile]] = field(default_factory=dict)

    def first(self, name: str) -> str | None:
        """The first value of field ``name``, or None when the form has none."""
        values = self.fields.get(name)
        return values[0] if values else None

    def cleanup(self) -> None:
        """Remove staged files that were not moved into the store (refused requests)."""
        for staged in (f for files in self.files.values() for f in files):
            if staged.path is not None:
                staged.path.unlink(missing_ok=True)


class _Part:
    def __init__(self):
        self.headers: dict[bytes, bytes] = {}
        self.name = ""
        self.filename: str | None = None
        self.data = bytearray()
        self.handle = None
        self.writer: _GuardedWriter | None = None
        self.path: Path | None = None
        self.digest = hashlib.sha256()
        self.size = 0


async def parse_multipart(request: Request, incoming: Path, *, max_files: int = 1000) -> ParsedForm:
    """Stream a multipart body into ``incoming/``; file parts become ``StagedFile``s, fields strings."""
    content_type = request.headers.get("content-type", "")
    kind, params = parse_options_header(content_type)
    if kind != b"multipart/form-data" or b"boundary" not in params:
        raise InvalidInput(
            "send the scan as multipart/form-data with a 'file' field",
            code="unsupported_media_type",
            details={"content_type": content_type},
        )
    incoming.mkdir(parents=True, exist_ok=True)
    _check_declared_length(request, incoming)
    guard = _guard_of(request)
    form = ParsedForm()
    state: dict[str, Any] = {
        "part": None,
        "header_name": b"",
        "header_value": b"",
        "ended": False,
        "fields": 0,
        "field_bytes": 0,
    }
    opened: list[_Part] = []

    def on_part_begin() -> None:
        state["part"] = _Part()

    def check_header_size() -> None:
        if len(state["header_name"]) + len(state["header_value"]) > MAX_PART_HEADER_BYTES:
            raise InvalidInput(
                f"a form part's headers exceed {MAX_PART_HEADER_BYTES} bytes", code="malformed_multipart"
            )

    def on_header_field(data: bytes, start: int, end: int) -> None:
        state["header_name"] += data[start:end]
        check_header_size()

    def on_header_value(data: bytes, start: int, end: int) -> None:
        state["header_value"] += data[start:end]
        check_header_size()

    def on_header_end() -> None:
        state["part"].headers[state["header_name"].lower()] = state["header_value"]
        state["header_name"], state["header_value"] = b"", b""

    def on_headers_finished() -> None:
        part = state["part"]
        _, options = parse_options_header(part.headers.get(b"content-disposition", b""))
        part.name = options.get(b"name", b"").decode("utf-8", "replace")
        if b"filename" in options:
            if len(opened) >= max_files:
                raise InvalidInput(f"at most {max_files} files per request", code="too_many_files")
            part.filename = printable_name(options[b"filename"].decode("utf-8", "replace"))
            part.path = incoming / f"{uuid.uuid4().hex}.part"
            part.handle = open(part.path, "wb")  # noqa: SIM115  (closed in on_part_end or on error)
            part.writer = _GuardedWriter(part.handle, part.path, guard)
            opened.append(part)
        else:
            state["fields"] += 1
            if state["fields"] > MAX_FIELDS:
                raise InvalidInput(f"at most {MAX_FIELDS} fields per form", code="too_many_fields")

    def on_part_data(data: bytes, start: int, end: int) -> None:
        part = state["part"]
        chunk = data[start:end]
        if part.handle is None:
            if len(part.data) + len(chunk) > MAX_FIELD_BYTES:
                raise InvalidInput(
                    f"form field {printable_name(part.name)[:64]!r} exceeds {MAX_FIELD_BYTES} bytes",
                    code="field_too_large",
                )
            state["field_bytes"] += len(chunk)
            if state["field_bytes"] > MAX_FIELDS_TOTAL_BYTES:
                raise InvalidInput(
                    f"the form's fields exceed {MAX_FIELDS_TOTAL_BYTES} bytes together", code="form_too_large"
                )
            part.data.extend(chunk)
        else:
            part.writer.write(chunk)
            part.digest.update(chunk)
            part.size += len(chunk)

    def on_part_end() -> None:
        part = state["part"]
        if part.handle is None:
            form.fields.setdefault(part.name, []).append(part.data.decode("utf-8", "replace"))
            return
        part.handle.close()
        staged = StagedFile(
            filename=part.filename or "scan", size=part.size, sha256=part.digest.hexdigest(), path=part.path
        )
        form.files.setdefault(part.name, []).append(staged)

    def on_end() -> None:
        state["ended"] = True

    callbacks: MultipartCallbacks = {
        "on_end": on_end,
        "on_part_begin": on_part_begin,
        "on_header_field": on_header_field,
        "on_header_value": on_header_value,
        "on_header_end": on_header_end,
        "on_headers_finished": on_headers_finished,
        "on_part_data": on_part_data,
        "on_part_end": on_part_end,
    }
    parser = MultipartParser(params[b"boundary"], callbacks)
    try:
        async for chunk in request.stream():
            parser.write(chunk)
        parser.finalize()
        if not state["ended"]:  # the closing boundary never came: a dropped or truncated upload
            raise InvalidInput(
                "the multipart body ended before its closing boundary", code="malformed_multipart"
            )
    except BaseException as exc:
        for part in opened:
            if part.handle is not None and not part.handle.closed:
                part.handle.close()
            assert part.path is not None  # a part is opened only once its file has a path
            part.path.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS:  # e.g. closing flushed into a full disk
            raise InsufficientStorage("the server's storage is full or read-only; retry later") from exc
        typed = (InvalidInput, UploadTooLarge, RequestBodyTimeout, InsufficientStorage)
        if isinstance(exc, typed) or not isinstance(exc, Exception):
            raise
        raise InvalidInput(f"malformed multipart body: {exc}", code="malformed_multipart") from exc
    return form


async def receive_raw(request: Request, target: Path) -> tuple[int, str]:
    """Stream a raw body into ``target`` (fsynced); returns (size, sha256)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    _check_declared_length(request, target.parent)
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp")
    digest, size = hashlib.sha256(), 0
    try:
        with open(tmp, "wb") as fh:
            writer = _GuardedWriter(fh, tmp, _guard_of(request))
            async for chunk in request.stream():
                writer.write(chunk)
                digest.update(chunk)
                size += len(chunk)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS:
            raise InsufficientStorage("the server's storage is full or read-only; retry later") from exc
        raise
    return size, digest.hexdigest()
