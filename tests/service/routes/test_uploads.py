"""The resumable upload routes: parts, limits, commit races, expiry and deletion."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from tests.service.conftest import assert_error
from tests.worker.helpers import write_scan
from worker.db import session_scope

pytestmark = pytest.mark.anyio


async def test_resumable_upload_then_reconstruct_with_upload_id(client, sender, tmp_path):
    data = write_scan(tmp_path / "big.ply", n=3000).read_bytes()
    part = 32 * 1024
    created = await client.post("/uploads", json={"filename": "big.ply", "size": len(data)})
    assert created.status_code == 201, created.text
    upload = created.json()
    chunks = [data[i : i + part] for i in range(0, len(data), part)]
    for number, chunk in enumerate(chunks[:-1], 1):
        r = await client.put(f"/uploads/{upload['id']}/parts/{number}", content=chunk)
        assert r.status_code == 200, r.text
    early = await client.post(f"/uploads/{upload['id']}/commit")
    assert_error(early, 409, "upload_incomplete")
    status = await client.get(f"/uploads/{upload['id']}")  # resume: which parts are there?
    assert status.json()["parts"] == list(range(1, len(chunks)))
    await client.put(f"/uploads/{upload['id']}/parts/{len(chunks)}", content=chunks[-1])
    committed = await client.post(f"/uploads/{upload['id']}/commit")
    assert committed.json()["status"] == "committed"
    r = await client.post("/reconstruct", files={"unused": ("x", b"")}, data={"upload_id": upload["id"]})
    assert r.status_code == 202, r.text
    assert r.json()["input"]["bytes"] == len(data)


async def test_upload_part_over_part_limit_is_413(client):
    upload = (await client.post("/uploads", json={"filename": "a.ply", "size": 10**6})).json()
    r = await client.put(f"/uploads/{upload['id']}/parts/1", content=b"z" * (65 * 1024))
    assert_error(r, 413, "upload_too_large")


async def test_upload_parts_never_hold_more_than_the_declared_size(client):
    upload = (await client.post("/uploads", json={"filename": "a.ply", "size": 100})).json()
    assert (await client.put(f"/uploads/{upload['id']}/parts/1", content=b"a" * 60)).status_code == 200
    err = assert_error(
        await client.put(f"/uploads/{upload['id']}/parts/2", content=b"b" * 41), 413, "exceeds_declared_size"
    )
    assert err["details"] == {"upload_id": upload["id"], "declared_bytes": 100, "would_hold_bytes": 101}

    async def chunked():  # no Content-Length: refused once received, nothing kept
        yield b"c" * 30
        yield b"c" * 30

    assert_error(
        await client.put(f"/uploads/{upload['id']}/parts/3", content=chunked()), 413, "exceeds_declared_size"
    )
    assert (await client.get(f"/uploads/{upload['id']}")).json()["parts"] == [1]
    # re-sending a part replaces it, so its old size does not count
    assert (await client.put(f"/uploads/{upload['id']}/parts/1", content=b"a" * 100)).status_code == 200
    assert (await client.post(f"/uploads/{upload['id']}/commit")).json()["status"] == "committed"


async def test_delete_upload_removes_an_open_one_and_refuses_one_a_job_reads(client, sender, app, tmp_path):
    store = app.state.store
    opened = (await client.post("/uploads", json={"filename": "a.ply", "size": 10})).json()
    await client.put(f"/uploads/{opened['id']}/parts/1", content=b"x" * 5)
    assert (await client.delete(f"/uploads/{opened['id']}")).status_code == 204
    assert_error(await client.get(f"/uploads/{opened['id']}"), 404, "upload_not_found")
    assert store.list(f"uploads/{opened['id']}") == []
    data = write_scan(tmp_path / "s.ply", n=300).read_bytes()
    used = (await client.post("/uploads", json={"filename": "s.ply", "size": len(data)})).json()
    await client.put(f"/uploads/{used['id']}/parts/1", content=data)
    await client.post(f"/uploads/{used['id']}/commit")
    job = (
        await client.post("/reconstruct", files={"unused": ("x", b"")}, data={"upload_id": used["id"]})
    ).json()
    err = assert_error(await client.delete(f"/uploads/{used['id']}"), 409, "upload_in_use")
    assert err["details"]["job_ids"] == [job["id"]]
    assert (await client.delete(f"/jobs/{job['id']}")).status_code == 204
    assert (await client.delete(f"/uploads/{used['id']}")).status_code == 204


async def test_open_uploads_expire_and_are_capped_per_tenant(client, settings):
    import time

    from worker import jobs

    old = (await client.post("/uploads", json={"filename": "old.ply", "size": 10})).json()
    with session_scope(settings.resolved_database_url) as session:
        session.get(jobs.Upload, old["id"]).created_at = time.time() - settings.upload_expiry_seconds - 1
        session.commit()
    fresh = [
        (await client.post("/uploads", json={"filename": f"{i}.ply", "size": 10})).json() for i in range(2)
    ]
    assert_error(await client.get(f"/uploads/{old['id']}"), 404, "upload_not_found")  # swept on create
    settings.max_open_uploads = 2
    err = assert_error(
        await client.post("/uploads", json={"filename": "x.ply", "size": 10}), 429, "too_many_open_uploads"
    )
    assert "retry_after" in err["details"]
    await client.delete(f"/uploads/{fresh[0]['id']}")
    assert (await client.post("/uploads", json={"filename": "x.ply", "size": 10})).status_code == 201


async def test_a_created_upload_is_in_the_job_store_before_its_201_leaves(settings, sender):
    import httpx

    from service.app import create_app
    from worker import jobs

    app = create_app(settings, sender=sender)
    stored_when_answered: list[int] = []

    async def watching(scope, receive, send):
        async def watched_send(message):
            if message["type"] == "http.response.start":
                with session_scope(settings.resolved_database_url) as session:
                    stored_when_answered.append(len(session.scalars(select(jobs.Upload)).all()))
            await send(message)

        await app(scope, receive, watched_send)

    transport = httpx.ASGITransport(app=watching, client=("127.0.0.1", 5555))
    async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as client:
        created = await client.post("/uploads", json={"filename": "a.ply", "size": 10})
    assert created.status_code == 201
    # a client that PUTs its first part the moment the 201 arrives must find the upload
    assert stored_when_answered == [1]


async def test_concurrent_commits_and_a_delete_of_one_upload_never_answer_500(client, tmp_path):
    import asyncio

    data = write_scan(tmp_path / "s.ply", n=3000).read_bytes()
    for _ in range(3):
        upload = (await client.post("/uploads", json={"filename": "s.ply", "size": len(data)})).json()
        for number, start in enumerate(range(0, len(data), 64 * 1024), 1):
            await client.put(
                f"/uploads/{upload['id']}/parts/{number}", content=data[start : start + 64 * 1024]
            )
        answers = await asyncio.gather(
            *[client.post(f"/uploads/{upload['id']}/commit") for _ in range(4)],
            client.delete(f"/uploads/{upload['id']}"),
        )
        *commits, deleted = answers
        assert all(r.status_code in (200, 404, 409) for r in commits), [r.text for r in commits]
        assert deleted.status_code in (204, 409), deleted.text
        if deleted.status_code == 409:
            assert deleted.json()["error"]["code"] == "upload_changed"
        keys = {r.json()["id"] for r in commits if r.status_code == 200}
        assert keys <= {upload["id"]}
