"""The web page: ``GET /`` and its static files under ``/ui/`` (shipped in ``service/static``).

The page is plain ES modules talking to the same public API as every other client; its only
JavaScript dependency, three.js, is vendored by ``scripts/vendor_js.sh`` into
``service/static/vendor`` (no CDN: factory networks are often offline). Files are served by
explicit path lookup inside the static directory, never by joining an unchecked path, and
with a Content-Security-Policy that allows only this origin's scripts.
"""

from __future__ import annotations

import mimetypes
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, Response
from starlette.exceptions import HTTPException

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"

#: what the page may load: its own scripts, styles, workers and blob: URLs (artifact downloads
#: and parsed uploads); WebGL needs nothing more. 'unsafe-inline' styles: three.js sets inline
#: styles on its canvas.
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' blob: data:; connect-src 'self' blob:; object-src 'none'; "
    "base-uri 'none'; frame-ancestors 'none'"
)
HEADERS = {
    "Content-Security-Policy": CSP,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    # the app files change with each release and are small; the browser revalidates (ETag)
    "Cache-Control": "no-cache",
}
#: ES modules must be served with a JavaScript MIME type; some systems' mime tables lack .mjs
MEDIA_TYPES = {".js": "text/javascript", ".mjs": "text/javascript", ".css": "text/css", ".md": "text/plain"}

router = APIRouter(include_in_schema=False)


def static_file(path: str) -> Path:
    """The file ``path`` names inside ``STATIC_DIR``; 404 (the API's ``not_found``) otherwise."""
    target = (STATIC_DIR / path).resolve()
    if not target.is_relative_to(STATIC_DIR) or not target.is_file():
        raise HTTPException(404, f"no such file {path!r}")
    return target


def _serve(target: Path, request: Request) -> Response:
    stat = target.stat()
    etag = f'"{stat.st_mtime_ns:x}-{stat.st_size:x}"'
    headers = {**HEADERS, "ETag": etag}
    if etag in [t.strip() for t in request.headers.get("if-none-match", "").split(",")]:
        return Response(status_code=304, headers=headers)
    media_type = MEDIA_TYPES.get(target.suffix) or mimetypes.guess_type(target.name)[0]
    return FileResponse(target, media_type=media_type or "application/octet-stream", headers=headers)


@router.api_route("/", methods=["GET", "HEAD"])
def index(request: Request) -> Response:
    """The single-page UI."""
    return _serve(static_file("index.html"), request)


@router.api_route("/ui/{path:path}", methods=["GET", "HEAD"])
def ui_file(path: str, request: Request) -> Response:
    """A static file of the page (its modules, styles, vendored three.js)."""
    return _serve(static_file(path), request)
