"""Artifact download: streamed from the store, strong ETag (the file's SHA-256), Range requests."""

from __future__ import annotations

import os
from pathlib import PurePosixPath

from fastapi import APIRouter, Request, Response
from fastapi.responses import FileResponse, StreamingResponse
from starlette.responses import MalformedRangeHeader
from starlette.responses import RangeNotSatisfiable as StarletteRangeNotSatisfiable

from models.errors import InvalidInput
from service.deps import SessionDep, StoreDep, TenantDep
from service.routes.common import errors
from worker import jobs
from worker.artifacts import LocalArtifactStore
from worker.errors import ArtifactNotFound, JobNotReady, RangeNotSatisfiable

router = APIRouter(tags=["artifacts"])


def artifact_of(job: jobs.Job, name: str) -> dict:
    """The stored record of artifact ``name`` (``mesh.glb``, ``objects/00/mesh.glb``, ...).

    The path-traversal guard: only a name the worker recorded on the row is served (an exact
    key lookup, never a path built from the request), and a name with ``..``, a backslash or a
    leading ``/`` is refused outright; the store's key check (``LocalArtifactStore._path``) stays
    as the second line.
    """
    if job.status != jobs.SUCCEEDED:
        raise JobNotReady(job.id, job.status)
    parts = PurePosixPath(name).parts
    unsafe = not parts or name.startswith("/") or "\\" in name or ".." in parts
    if unsafe or name not in job.artifacts:
        raise ArtifactNotFound(job.id, name, list(job.artifacts))
    return job.artifacts[name]


def download_name(name: str) -> str:
    """The Content-Disposition file name: ``objects/00/mesh.glb`` -> ``objects_00_mesh.glb``."""
    return name.replace("/", "_")


def check_range(request: Request, response: Response, size: int, name: str) -> None:
    """Refuse a bad ``Range`` before streaming, as typed errors in the one JSON shape (Starlette's
    FileResponse would answer them in plain text): malformed -> 400 ``malformed_range``, outside
    the file -> 416 ``range_not_satisfiable`` with ``Content-Range: bytes */size``.

    Same rules as Starlette's own (its parser is reused, so a Range it would serve is never
    refused here); a Range it would ignore (``If-Range`` not matching) is not checked.
    """
    http_range = request.headers.get("range")
    if http_range is None or request.method not in ("GET", "HEAD"):
        return
    if_range = request.headers.get("if-range")
    if if_range is not None and (
        if_range.startswith("W/")
        or if_range not in (response.headers.get("etag"), response.headers.get("last-modified"))
    ):
        return
    try:
        FileResponse._parse_range_header(http_range, size)
    except MalformedRangeHeader as exc:
        raise InvalidInput(
            f"malformed Range header {http_range!r}: {exc.content}",
            code="malformed_range",
            details={"range": http_range},
        ) from None
    except StarletteRangeNotSatisfiable:
        raise RangeNotSatisfiable(name, size) from None


def not_modified(request: Request, etag: str) -> bool:
    """RFC 9110 13.1.2: ``If-None-Match`` is ``*`` (any current representation) or lists a tag
    equal to ``etag`` by weak comparison (``W/"x"`` matches ``"x"``).
    """
    header = request.headers.get("if-none-match")
    if header is None:
        return False
    tags = [t.strip() for t in header.split(",") if t.strip()]
    if "*" in tags:
        return True
    opaque = etag.removeprefix("W/")
    return any(t.removeprefix("W/") == opaque for t in tags)


def file_response(request: Request, path, etag: str, media_type: str, filename: str) -> Response:
    """FileResponse (streams, answers Range with 206) plus conditional GET on the ETag."""
    if not_modified(request, etag):
        return Response(status_code=304, headers={"ETag": etag})
    stat = os.stat(path)
    response = FileResponse(
        path,
        media_type=media_type,
        filename=filename,
        stat_result=stat,
        content_disposition_type="attachment",
        headers={"ETag": etag, "Accept-Ranges": "bytes", "Cache-Control": "private, max-age=86400"},
    )
    check_range(request, response, stat.st_size, filename)
    return response


def stream_response(request: Request, store, key: str, etag: str, media_type: str, filename: str) -> Response:
    """The same answers as ``file_response`` for a store without local files (S3): the object
    streamed from the store, one ``Range`` -> 206 (one ranged GetObject). Several ranges are
    answered with the whole object (200), which RFC 9110 allows.
    """
    if not_modified(request, etag):
        return Response(status_code=304, headers={"ETag": etag})
    size, _ = store.stat(key)
    headers = {
        "ETag": etag,
        "Accept-Ranges": "bytes",
        "Cache-Control": "private, max-age=86400",
        "Content-Disposition": f'attachment; filename="{filename}"',
    }
    check_range(request, Response(headers={"ETag": etag}), size, filename)
    if request.method == "HEAD":
        headers["Content-Length"] = str(size)
        return Response(status_code=200, media_type=media_type, headers=headers)
    http_range, if_range = request.headers.get("range"), request.headers.get("if-range")
    ranges = []
    if http_range is not None and (if_range is None or if_range == etag):
        ranges = FileResponse._parse_range_header(http_range, size)
    if len(ranges) == 1:
        start, end = ranges[0]
        headers.update(
            {"Content-Range": f"bytes {start}-{end - 1}/{size}", "Content-Length": str(end - start)}
        )
        body = store.iter_range(key, start, end)
        return StreamingResponse(body, status_code=206, media_type=media_type, headers=headers)
    headers["Content-Length"] = str(size)
    return StreamingResponse(store.iter_range(key), media_type=media_type, headers=headers)


@router.get(
    "/jobs/{job_id}/artifacts/{name:path}",
    response_class=FileResponse,
    responses={
        200: {"content": {"model/gltf-binary": {}, "application/json": {}}},
        206: {"description": "partial content (Range)"},
        304: {"description": "not modified"},
        **errors(401, 404, 409, 416),
    },
)
def get_artifact(
    job_id: str, name: str, request: Request, session: SessionDep, store: StoreDep, tenant: TenantDep
) -> Response:
    """An artifact of a succeeded job: ``mesh.<ext>`` / ``mesh_lod<k>.<ext>`` for each requested
    format (glb, ply, obj, stl, usdz, usd), ``completed.ply``, ``metrics.json``, ``preview.png``;
    with ``mode=all`` also ``objects/NN/mesh.<ext>`` (+ LODs) and ``scene.glb``.
    """
    return artifact_response(job_id, name, request, session, store, tenant)


@router.head(
    "/jobs/{job_id}/artifacts/{name:path}",
    response_class=Response,
    responses={
        200: {"description": "the artifact's headers (size, ETag, type), no body"},
        304: {"description": "not modified"},
        **errors(401, 404, 409),
    },
)
def head_artifact(
    job_id: str, name: str, request: Request, session: SessionDep, store: StoreDep, tenant: TenantDep
) -> Response:
    """The headers a GET of the artifact would answer with (Content-Length, ETag, Content-Type), no body."""
    return artifact_response(job_id, name, request, session, store, tenant)


def artifact_response(job_id: str, name: str, request: Request, session, store, tenant) -> Response:
    """The GET or HEAD answer for one artifact (conditional, ranged, streamed)."""
    artifact = artifact_of(jobs.get_job(session, tenant, job_id), name)
    if not isinstance(store, LocalArtifactStore):
        etag = f'"{artifact["sha256"]}"'
        return stream_response(
            request, store, artifact["key"], etag, artifact["media_type"], download_name(name)
        )
    return file_response(
        request,
        store.local_path(artifact["key"]),
        f'"{artifact["sha256"]}"',
        artifact["media_type"],
        download_name(name),
    )
