"""Hostile input through the API (issue table row 4, and the path-traversal part of row 11): every
file of the corpus is answered with a typed 4xx in the one JSON error shape, or accepted and then
failed by the worker with its reason; never a 5xx, never slow, never a file outside the store.
"""

from __future__ import annotations

import os
import time

import pytest

from models.reconstruct import reconstruct as pipeline_reconstruct
from tests.security.corpus import corpus

pytestmark = pytest.mark.anyio

CORPUS = corpus()
REFUSE_WITHIN_S = 5.0
"""a hostile file is answered within this (the bombs' target is 1 s; the slack is for a loaded CI machine)"""


@pytest.fixture(scope="module", autouse=True)
def warm_readers():
    """Import every reader once, so the first file's time is not the imports' time."""
    import laspy  # noqa: F401
    import pye57  # noqa: F401

    from models.io import read_cloud
    from tests.reliability.harness import scan_bytes

    read_cloud(scan_bytes(400))


@pytest.mark.parametrize("name", sorted(CORPUS))
async def test_hostile_file_gets_a_typed_answer(client, sender, name):
    started = time.monotonic()
    r = await client.post("/reconstruct", files={"file": (name, CORPUS[name])}, data={"method": "poisson"})
    took = time.monotonic() - started
    assert r.status_code < 500, r.text
    assert took < REFUSE_WITHIN_S, took
    if r.status_code == 202:  # parsed fine: the pipeline must fail it with a typed reason (or succeed)
        status = sender.run(r.json()["id"], reconstruct=pipeline_reconstruct)
        job = (await client.get(f"/jobs/{r.json()['id']}")).json()
        assert status in ("succeeded", "failed"), job
        if status == "failed":
            assert job["error"]["code"] not in ("internal_error",), job["error"]
        print(f"{name}: 202 -> {status} {job['error'] and job['error']['code']}")
        return
    body = r.json()
    assert 400 <= r.status_code < 500 and set(body) == {"error"}, r.text
    assert set(body["error"]) == {"code", "message", "details"} and body["error"]["code"] != "internal_error"
    print(f"{name}: {r.status_code} {body['error']['code']} in {took:.2f} s")


TRAVERSAL_NAMES = [
    "../../../../evil.ply",
    "..\\..\\evil.ply",
    "/tmp/evil.ply",
    "....//evil.ply",
    "evil.ply\x00.txt",
]


def files_outside(root, allowed_prefixes: list[str]) -> list[str]:
    """Files under ``root`` named like the attack, outside the allowed store prefixes."""
    return [
        p.relative_to(root).as_posix()
        for p in root.rglob("*evil*")
        if p.is_file() and not any(p.relative_to(root).as_posix().startswith(a) for a in allowed_prefixes)
    ]


@pytest.mark.parametrize("filename", TRAVERSAL_NAMES)
async def test_path_traversal_in_upload_names_stays_inside_the_store(client, sender, settings, filename):
    from tests.reliability.harness import scan_bytes

    r = await client.post(
        "/reconstruct", files={"file": (filename, scan_bytes(400))}, data={"method": "poisson"}
    )
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    up = await client.post("/uploads", json={"filename": filename, "size": len(scan_bytes(400))})
    assert up.status_code == 201, up.text
    upload_id = up.json()["id"]
    assert (await client.put(f"/uploads/{upload_id}/parts/1", content=scan_bytes(400))).status_code == 200
    assert (await client.post(f"/uploads/{upload_id}/commit")).status_code == 200
    allowed = [f"artifacts/inputs/{job_id}/", f"artifacts/uploads/{upload_id}/"]
    assert files_outside(settings.data_dir, allowed) == []
    assert not (settings.data_dir.parent / "evil.ply").exists() and not os.path.exists("/tmp/evil.ply")


async def test_artifact_names_and_part_numbers_cannot_escape(client, sender):
    from tests.reliability.harness import scan_bytes

    r = await client.post(
        "/reconstruct", files={"file": ("s.ply", scan_bytes(400))}, data={"method": "poisson"}
    )
    job_id = r.json()["id"]
    assert sender.run(job_id) == "succeeded"
    for name in (
        "..%2F..%2Fjobs.sqlite3",
        "%2e%2e%2f%2e%2e%2fjobs.sqlite3",
        "..%5c..%5cjobs.sqlite3",
        "mesh.glb%00",
    ):
        a = await client.get(f"/jobs/{job_id}/artifacts/{name}")
        assert a.status_code == 404 and a.json()["error"]["code"] in ("artifact_not_found", "not_found"), (
            a.text
        )
    up = (await client.post("/uploads", json={"filename": "s.ply", "size": 3})).json()["id"]
    for number in ("-1", "0", "999999999", "1e3", "..%2F1"):
        p = await client.put(f"/uploads/{up}/parts/{number}", content=b"abc")
        assert 400 <= p.status_code < 500 and set(p.json()) == {"error"}, (number, p.text)
