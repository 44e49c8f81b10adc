"""Streaming multipart parsing into the incoming folder."""

from __future__ import annotations

import hashlib

import httpx
import pytest
from fastapi import FastAPI, Request

from service.errors import install_error_handlers
from service.uploads import parse_multipart

pytestmark = pytest.mark.anyio


@pytest.fixture
def echo_app(tmp_path):
    app = FastAPI()
    install_error_handlers(app)

    @app.post("/echo")
    async def echo(request: Request):
        form = await parse_multipart(request, tmp_path / "incoming")
        return {
            "fields": form.fields,
            "files": {
                k: [(f.filename, f.size, f.sha256, f.path.read_bytes() == b"payload" * 1000) for f in v]
                for k, v in form.files.items()
            },
        }

    return app


async def test_parse_multipart_streams_files_to_disk_with_digest(echo_app):
    async with httpx.AsyncClient(transport=httpx.ASGITransport(app=echo_app), base_url="http://t") as c:
        r = await c.post("/echo", files={"file": ("scan.ply", b"payload" * 1000)}, data={"method": "poisson"})
    body = r.json()
    assert body["fields"] == {"method": ["poisson"]}
    assert body["files"]["file"] == [["scan.ply", 7000, hashlib.sha256(b"payload" * 1000).hexdigest(), True]]


@pytest.mark.parametrize(
    "body",
    [
        b"--B\r\nno headers end",
        b"garbage without boundary",
        b'--B\r\nContent-Disposition: form-data; name="file"; filename="a.ply"\r\n\r\ntrunc',
    ],
)
async def test_parse_multipart_malformed_or_truncated_body_is_400_and_leaves_no_file(
    echo_app, tmp_path, body
):
    async with httpx.AsyncClient(transport=httpx.ASGITransport(app=echo_app), base_url="http://t") as c:
        r = await c.post("/echo", content=body, headers={"Content-Type": "multipart/form-data; boundary=B"})
    assert r.status_code == 400 and r.json()["error"]["code"] == "malformed_multipart"
    assert list((tmp_path / "incoming").glob("*")) == []
