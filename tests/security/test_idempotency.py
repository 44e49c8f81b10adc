"""Duplicate submissions (issue table row 10): concurrent duplicates with one Idempotency-Key make
exactly one batch (or job); a replay returns the same resource; another body with the key is 409;
a resubmit without a key is a new resource.
"""

from __future__ import annotations

import asyncio
import sqlite3
import uuid

import pytest

from tests.reliability.harness import scan_bytes

pytestmark = pytest.mark.anyio

DUPLICATES = 8


def batch_files(seed: int = 0) -> list:
    return [("files", (f"s{i}.ply", scan_bytes(400, seed=seed + i))) for i in range(3)]


def count(settings, table: str) -> int:
    with sqlite3.connect(settings.data_dir / "jobs.sqlite3") as conn:
        return conn.execute(f"SELECT count(*) FROM {table}").fetchone()[0]


async def test_concurrent_duplicate_batches_make_one_batch(client, settings):
    key = uuid.uuid4().hex
    files = batch_files()
    answers = await asyncio.gather(
        *[
            client.post("/batches", files=files, data={"method": "poisson"}, headers={"Idempotency-Key": key})
            for _ in range(DUPLICATES)
        ]
    )
    codes = sorted(r.status_code for r in answers)
    assert set(codes) <= {202, 409} and 202 in codes, [r.text for r in answers]
    assert all(r.json()["error"]["code"] == "idempotency_conflict" for r in answers if r.status_code == 409)
    ids = {r.json()["id"] for r in answers if r.status_code == 202}
    assert len(ids) == 1
    assert (count(settings, "c2r3d_batches"), count(settings, "c2r3d_jobs")) == (1, 3)
    inputs = settings.resolved_artifact_root / "inputs"
    assert len(list(inputs.iterdir())) == 3  # the losers' stored inputs were removed
    replay = await client.post(
        "/batches", files=files, data={"method": "poisson"}, headers={"Idempotency-Key": key}
    )
    first = next(r for r in answers if r.status_code == 202).json()
    assert replay.status_code == 202 and replay.json()["id"] == first["id"]
    assert [j["id"] for j in replay.json()["jobs"]] == [j["id"] for j in first["jobs"]]
    other = await client.post(
        "/batches", files=batch_files(seed=10), data={"method": "poisson"}, headers={"Idempotency-Key": key}
    )
    assert other.status_code == 409 and other.json()["error"]["code"] == "idempotency_conflict"
    fresh = await client.post("/batches", files=files, data={"method": "poisson"})
    assert fresh.status_code == 202 and fresh.json()["id"] != first["id"]
    assert (count(settings, "c2r3d_batches"), count(settings, "c2r3d_jobs")) == (2, 6)


async def test_concurrent_duplicate_jobs_make_one_job(client, settings):
    key = uuid.uuid4().hex
    scan = scan_bytes(400)
    answers = await asyncio.gather(
        *[
            client.post(
                "/reconstruct",
                files={"file": ("s.ply", scan)},
                data={"method": "poisson"},
                headers={"Idempotency-Key": key},
            )
            for _ in range(DUPLICATES)
        ]
    )
    assert {r.status_code for r in answers} <= {202, 409}, [r.text for r in answers]
    assert len({r.json()["id"] for r in answers if r.status_code == 202}) == 1
    assert count(settings, "c2r3d_jobs") == 1
    other = await client.post(
        "/reconstruct",
        files={"file": ("s.ply", scan)},
        data={"method": "ball-pivoting"},
        headers={"Idempotency-Key": key},
    )
    assert other.status_code == 409
