"""Bad input never answers 500: every documented call, fed garbage, answers < 500 in the error shape."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.anyio

GARBAGE_BODIES = [
    {"content": b"\x00\xff" * 64, "headers": {"Content-Type": "application/octet-stream"}},
    {"content": b"{not json", "headers": {"Content-Type": "application/json"}},
    {"content": b'{"items": [{"upload_id": 5}]}', "headers": {"Content-Type": "application/json"}},
    {"content": b"--X\r\n\r\n", "headers": {"Content-Type": "multipart/form-data; boundary=X"}},
    {"content": b"a=1&b=2", "headers": {"Content-Type": "application/x-www-form-urlencoded"}},
]


async def test_every_call_with_garbage_answers_below_500_in_the_error_shape(client):
    spec = (await client.get("/openapi.json")).json()
    checked = 0
    for template, operations in spec["paths"].items():
        path = (
            template.replace("{job_id}", "nope").replace("{batch_id}", "nope").replace("{upload_id}", "nope")
        )
        path = path.replace("{name}", "..%2F..%2Fetc%2Fpasswd").replace("{number}", "-3")
        for method in operations:
            for body in GARBAGE_BODIES if method in ("post", "put") else [{}]:
                params = {"limit": "-1", "cursor": "%%%", "status": "exploded"} if method == "get" else {}
                r = await client.request(method.upper(), path, params=params, **body)
                checked += 1
                assert r.status_code < 500, (method, path, body, r.text)
                # a HEAD answer has no body (RFC 9110 9.3.2): its error is in the status alone
                if r.status_code >= 400 and method != "head":
                    assert set(r.json()) == {"error"}, (method, path, r.text)
    assert checked > 30
