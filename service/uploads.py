"""Streaming uploads under a byte limit.

``BodyLimitMiddleware`` counts request-body bytes *as they arrive* and answers 413 as soon as the
limit is crossed (or at once when ``Content-Length`` already says so), so an oversized body is
never spooled to disk. ``parse_multipart`` streams ``multipart/form-data`` straight into files
under ``<data_dir>/incoming`` (hashing as it goes) instead of FastAPI's ``UploadFile``, which
spools the whole body before the handler runs. ``receive_raw`` does the same for a raw body
(resumable-upload parts).
"""

from __future__ import annotations

import hashlib
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.requests import Request

from models.errors import InvalidInput
from service.errors import error_response
from worker.errors import UploadTooLarge
from worker.submit import StagedFile

MAX_FIELD_BYTES = 64 * 1024
"""a non-file form field larger than this is refused (options and metadata are small)"""


class BodyLimitMiddleware:
    """Pure ASGI middleware: 413 before the body is on disk, whatever parses it later."""

    def __init__(self, app, limit_for):
        self.app = app
        self.limit_for = limit_for
        """(scope) -> byte limit of this request's body"""

    async def __call__(self, scope, receive, send):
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

        async def counting_receive():
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    scope["c2r3d.body_too_large"] = limit
                    raise UploadTooLarge(limit)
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


@dataclass
class ParsedForm:
    fields: dict[str, list[str]] = field(default_factory=dict)
    files: dict[str, list[StagedFile]] = field(default_factory=dict)

    def first(self, name: str) -> str | None:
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
    form = ParsedForm()
    state = {"part": None, "header_name": b"", "header_value": b"", "ended": False}
    opened: list[_Part] = []

    def on_part_begin():
        state["part"] = _Part()

    def on_header_field(data, start, end):
        state["header_name"] += data[start:end]

    def on_header_value(data, start, end):
        state["header_value"] += data[start:end]

    def on_header_end():
        state["part"].headers[state["header_name"].lower()] = state["header_value"]
        state["header_name"], state["header_value"] = b"", b""

    def on_headers_finished():
        part = state["part"]
        _, options = parse_options_header(part.headers.get(b"content-disposition", b""))
        part.name = options.get(b"name", b"").decode("utf-8", "replace")
        if b"filename" in options:
            if len(opened) >= max_files:
                raise InvalidInput(f"at most {max_files} files per request", code="too_many_files")
            part.filename = options[b"filename"].decode("utf-8", "replace")
            part.path = incoming / f"{uuid.uuid4().hex}.part"
            part.handle = open(part.path, "wb")  # noqa: SIM115  (closed in on_part_end or on error)
            opened.append(part)

    def on_part_data(data, start, end):
        part = state["part"]
        chunk = data[start:end]
        if part.handle is None:
            if len(part.data) + len(chunk) > MAX_FIELD_BYTES:
                raise InvalidInput(f"form field {part.name!r} is too large", code="field_too_large")
            part.data.extend(chunk)
        else:
            part.handle.write(chunk)
            part.digest.update(chunk)
            part.size += len(chunk)

    def on_part_end():
        part = state["part"]
        if part.handle is None:
            form.fields.setdefault(part.name, []).append(part.data.decode("utf-8", "replace"))
            return
        part.handle.close()
        staged = StagedFile(
            filename=part.filename or "scan", size=part.size, sha256=part.digest.hexdigest(), path=part.path
        )
        form.files.setdefault(part.name, []).append(staged)

    def on_end():
        state["ended"] = True

    callbacks = dict(
        on_end=on_end,
        on_part_begin=on_part_begin,
        on_header_field=on_header_field,
        on_header_value=on_header_value,
        on_header_end=on_header_end,
        on_headers_finished=on_headers_finished,
        on_part_data=on_part_data,
        on_part_end=on_part_end,
    )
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
            part.path.unlink(missing_ok=True)
        if isinstance(exc, (InvalidInput, UploadTooLarge)) or not isinstance(exc, Exception):
            raise
        raise InvalidInput(f"malformed multipart body: {exc}", code="malformed_multipart") from exc
    return form


async def receive_raw(request: Request, target: Path) -> tuple[int, str]:
    """Stream a raw body into ``target`` (fsynced); returns (size, sha256)."""
    import os

    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp")
    digest, size = hashlib.sha256(), 0
    try:
        with open(tmp, "wb") as fh:
            async for chunk in request.stream():
                fh.write(chunk)
                digest.update(chunk)
                size += len(chunk)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return size, digest.hexdigest()
