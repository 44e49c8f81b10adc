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


def form_of(fields: list[tuple[str, bytes]], file_bytes: bytes | None = None) -> bytes:
    """A multipart body (boundary B) of ``fields``, then a file part when given."""
    out = bytearray()
    for name, value in fields:
        out += f'--B\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n'.encode() + value + b"\r\n"
    if file_bytes is not None:
        out += (
            b'--B\r\nContent-Disposition: form-data; name="file"; filename="a.ply"\r\n\r\n'
            + file_bytes
            + b"\r\n"
        )
    return bytes(out + b"--B--\r\n")


@pytest.mark.parametrize(
    ("fields", "code"),
    [
        ([(f"f{i}", b"") for i in range(20_000)], "too_many_fields"),
        ([(f"f{i}", b"x" * 60_000) for i in range(20)], "form_too_large"),
        ([("metadata", b"x" * 70_000)], "field_too_large"),
        ([("a" * 20_000, b"")], "malformed_multipart"),
    ],
    ids=["many empty fields", "many large fields", "one huge field", "a huge header"],
)
async def test_a_form_flood_is_refused_with_a_short_body_and_leaves_no_file(echo_app, tmp_path, fields, code):
    body = form_of(fields, file_bytes=b"payload")
    async with httpx.AsyncClient(transport=httpx.ASGITransport(app=echo_app), base_url="http://t") as c:
        r = await c.post("/echo", content=body, headers={"Content-Type": "multipart/form-data; boundary=B"})
    assert r.json()["error"]["code"] == code
    assert r.status_code == (400 if code == "malformed_multipart" else 413)
    assert len(r.content) < 1024
    assert list((tmp_path / "incoming").glob("*")) == []


async def test_a_form_at_the_field_limits_is_parsed(echo_app):
    fields = [(f"f{i}", b"v" * 4000) for i in range(256)]
    async with httpx.AsyncClient(transport=httpx.ASGITransport(app=echo_app), base_url="http://t") as c:
        r = await c.post(
            "/echo", content=form_of(fields), headers={"Content-Type": "multipart/form-data; boundary=B"}
        )
    assert r.status_code == 200 and len(r.json()["fields"]) == 256
