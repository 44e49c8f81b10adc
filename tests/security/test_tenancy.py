"""Tenant isolation (issue table row 8) and API keys at rest: another tenant's ids answer exactly
like ids that do not exist, on every id route, and change nothing.
"""

from __future__ import annotations

import sqlite3
import uuid

import httpx
import pytest

from tests.reliability.harness import scan_bytes
from worker import tenants

pytestmark = pytest.mark.anyio


def bearer(key: str) -> dict:
    return {"Authorization": f"Bearer {key}"}


ID_CALLS = [
    ("GET", "/jobs/{job}"),
    ("GET", "/jobs/{job}/artifacts/mesh.glb"),
    ("GET", "/jobs/{job}/artifacts/metrics.json"),
    ("GET", "/jobs/{job}/artifacts/preview.png"),
    ("POST", "/jobs/{job}/cancel"),
    ("POST", "/jobs/{queued}/cancel"),
    ("POST", "/jobs/{job}/restart"),
    ("DELETE", "/jobs/{job}"),
    ("DELETE", "/jobs/{queued}"),
    ("GET", "/batches/{batch}"),
    ("GET", "/uploads/{upload}"),
    ("PUT", "/uploads/{upload}/parts/1"),
    ("POST", "/uploads/{upload}/commit"),
]


async def alpha_objects(client, sender, alpha: str) -> dict[str, str]:
    """A succeeded job (with artifacts), a queued job, a batch and an open upload of tenant alpha."""
    files = {"file": ("scan.ply", scan_bytes(400))}
    done = await client.post("/reconstruct", files=files, data={"method": "poisson"}, headers=bearer(alpha))
    assert done.status_code == 202, done.text
    assert sender.run(done.json()["id"]) == "succeeded"
    queued = await client.post("/reconstruct", files=files, data={"method": "poisson"}, headers=bearer(alpha))
    batch = await client.post(
        "/batches",
        files=[("files", ("a.ply", scan_bytes(400, seed=1))), ("files", ("b.ply", scan_bytes(400, seed=2)))],
        data={"method": "poisson"},
        headers=bearer(alpha),
    )
    assert batch.status_code == 202, batch.text
    upload = await client.post("/uploads", json={"filename": "big.ply", "size": 10}, headers=bearer(alpha))
    assert upload.status_code == 201, upload.text
    return {
        "job": done.json()["id"],
        "queued": queued.json()["id"],
        "batch": batch.json()["id"],
        "upload": upload.json()["id"],
    }


def as_multipart(**fields: str) -> list:
    """Plain form fields sent as multipart/form-data parts (no file part)."""
    return [(name, (None, value)) for name, value in fields.items()]


def normalised(response, ident: str) -> tuple[int, dict]:
    """Status and body with the requested id blanked (a missing id's message names the id too)."""
    return response.status_code, _blank(response.json(), ident)


def _blank(value, ident: str):
    if isinstance(value, dict):
        return {k: _blank(v, ident) for k, v in value.items()}
    if isinstance(value, list):
        return [_blank(v, ident) for v in value]
    return value.replace(ident, "<id>") if isinstance(value, str) else value


async def test_other_tenants_ids_answer_like_missing_ids_on_every_route(client, sender, keys):
    alpha, beta = keys
    ids = await alpha_objects(client, sender, alpha)
    for method, template in ID_CALLS:
        kind = template.split("{", 1)[1].split("}", 1)[0]
        real, missing = ids[kind], uuid.uuid4().hex
        body = b"x" if method == "PUT" else None
        other = await client.request(
            method, template.format(**{kind: real}), headers=bearer(beta), content=body
        )
        absent = await client.request(
            method, template.format(**{kind: missing}), headers=bearer(beta), content=body
        )
        assert other.status_code == 404, (method, template, other.text)
        assert normalised(other, real) == normalised(absent, missing), (method, template)
    # the other tenant's upload cannot be submitted either
    other = await client.post(
        "/reconstruct", files=as_multipart(upload_id=ids["upload"], method="poisson"), headers=bearer(beta)
    )
    absent = await client.post(
        "/reconstruct", files=as_multipart(upload_id="0" * 32, method="poisson"), headers=bearer(beta)
    )
    assert other.status_code == 404 and normalised(other, ids["upload"]) == normalised(absent, "0" * 32)
    # listings are scoped
    listed = (await client.get("/jobs", headers=bearer(beta))).json()
    assert listed["count"] == 0
    by_batch = (await client.get("/jobs", params={"batch_id": ids["batch"]}, headers=bearer(beta))).json()
    assert by_batch["count"] == 0
    # nothing of alpha's changed
    job = (await client.get(f"/jobs/{ids['job']}", headers=bearer(alpha))).json()
    queued = (await client.get(f"/jobs/{ids['queued']}", headers=bearer(alpha))).json()
    assert job["status"] == "succeeded" and queued["status"] == "queued"
    glb = await client.get(f"/jobs/{ids['job']}/artifacts/mesh.glb", headers=bearer(alpha))
    assert glb.status_code == 200 and glb.content[:4] == b"glTF"
    assert (await client.get(f"/uploads/{ids['upload']}", headers=bearer(alpha))).status_code == 200
    assert (await client.get(f"/batches/{ids['batch']}", headers=bearer(alpha))).json()["id"] == ids["batch"]


@pytest.mark.parametrize("ident", ["%2e%2e", "..%2f..%2fjobs.sqlite3", "x" * 300, "%00", "' OR 1=1 --"])
async def test_malformed_ids_answer_404_not_500(client, keys, ident):
    alpha, _ = keys
    for template in (
        "/jobs/{}",
        "/jobs/{}/artifacts/mesh.glb",
        "/batches/{}",
        "/uploads/{}",
        "/jobs/{}/cancel",
    ):
        method = "POST" if template.endswith("cancel") else "GET"
        r = await client.request(method, template.format(ident), headers=bearer(alpha))
        assert r.status_code == 404, (template, ident, r.text)
        assert set(r.json()) == {"error"}


async def test_api_keys_are_stored_only_as_sha256(settings, keys):
    db_file = settings.data_dir / "jobs.sqlite3"
    with sqlite3.connect(db_file) as conn:
        rows = conn.execute("SELECT tenant, key_hash, hint FROM c2r3d_api_keys ORDER BY id").fetchall()
    assert [(t, h) for t, h, _ in rows] == [(t, tenants.hash_key(k)) for t, k in zip(("alpha", "beta"), keys)]
    for key, (_, key_hash, hint) in zip(keys, rows):
        assert key not in key_hash and key[len(tenants.KEY_PREFIX) :] not in hint
    raw = b"".join(p.read_bytes() for p in settings.data_dir.glob("jobs.sqlite3*"))
    for key in keys:  # not in the database file, its WAL or its journal
        assert key.encode() not in raw and key[len(tenants.KEY_PREFIX) :].encode() not in raw


async def test_near_miss_and_revoked_keys_are_refused(client, settings, keys):
    alpha, _ = keys
    for wrong in (
        alpha[:-1] + ("A" if alpha[-1] != "A" else "B"),
        "X" + alpha[1:],
        alpha + "=",
        alpha.upper(),
    ):
        r = await client.get("/jobs", headers=bearer(wrong))
        assert r.status_code == 401 and r.json()["error"]["code"] == "unauthorized", wrong
    assert (await client.get("/jobs", headers={"X-API-Key": alpha})).status_code == 200
    from worker.db import session_scope

    with session_scope(settings.resolved_database_url) as session:
        assert tenants.revoke_key(session, alpha[:10]) == 1
    assert (await client.get("/jobs", headers=bearer(alpha))).status_code == 401


async def test_repeated_bad_keys_from_one_address_get_429(client, app, settings, keys):
    alpha, _ = keys
    codes = [
        (await client.get("/jobs", headers=bearer(f"c2r3d_guess{i:04d}"))).status_code
        for i in range(settings.bad_keys_per_minute + 3)
    ]
    assert codes == [401] * settings.bad_keys_per_minute + [429] * 3
    limited = await client.get("/jobs", headers=bearer("c2r3d_guess-again"))
    assert limited.json()["error"]["code"] == "rate_limited" and int(limited.headers["retry-after"]) > 0
    assert (await client.get("/jobs", headers=bearer(alpha))).status_code == 200  # a real key still works
    other = httpx.ASGITransport(app=app, client=("203.0.113.9", 5555))  # another address is not limited
    async with httpx.AsyncClient(transport=other, base_url="http://testserver") as c:
        assert (await c.get("/jobs", headers=bearer("c2r3d_guess"))).status_code == 401
