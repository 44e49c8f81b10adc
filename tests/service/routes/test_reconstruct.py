"""POST /reconstruct, /estimate and /batches through the ASGI app (no broker: a recording sender)."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from tests.service.conftest import assert_error
from tests.worker.helpers import write_scan
from worker.db import session_scope

pytestmark = pytest.mark.anyio


@pytest.fixture
def scan_bytes(tmp_path):
    return write_scan(tmp_path / "scan.ply", n=400).read_bytes()


async def test_reconstruct_accepts_a_scan_with_202_and_links(client, sender, scan_bytes):
    r = await client.post(
        "/reconstruct",
        files={"file": ("part.ply", scan_bytes)},
        data={"method": "poisson", "resolution": "64", "metadata": '{"asset_id": "P-1"}'},
    )
    assert r.status_code == 202, r.text
    job = r.json()
    assert (
        job["status"] == "queued"
        and job["metadata"] == {"asset_id": "P-1"}
        and job["options"]["resolution"] == 64
    )
    assert r.headers["location"] == f"/jobs/{job['id']}" and sender.sent == [job["id"]]
    assert job["input"]["format"] == "ply" and job["links"]["self"] == f"/jobs/{job['id']}"


async def test_reconstruct_same_idempotency_key_same_job_other_body_409(client, sender, scan_bytes, tmp_path):
    headers = {"Idempotency-Key": "abc-1"}
    first = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)}, headers=headers)
    again = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)}, headers=headers)
    assert first.status_code == again.status_code == 202 and first.json()["id"] == again.json()["id"]
    other = write_scan(tmp_path / "b.ply", n=400, seed=3).read_bytes()
    conflict = await client.post("/reconstruct", files={"file": ("a.ply", other)}, headers=headers)
    assert_error(conflict, 409, "idempotency_conflict")
    assert len(sender.sent) == 1


async def test_reconstruct_unrecognised_file_is_415(client, sender):
    r = await client.post("/reconstruct", files={"file": ("x.bin", b"\x00\x9f\x13 garbage" * 50)})
    assert_error(r, 415)
    assert sender.sent == []


async def test_reconstruct_corrupt_ply_is_422(client):
    r = await client.post(
        "/reconstruct",
        files={
            "file": ("x.ply", b"ply\nformat ascii 1.0\nelement vertex 9\nproperty float x\nend_header\n1\n")
        },
    )
    assert_error(r, 422)


async def test_reconstruct_bad_option_is_422_validation_error(client, scan_bytes):
    r = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)}, data={"resolution": "4"})
    err = assert_error(r, 422, "validation_error")
    assert err["details"]["errors"][0]["loc"] == ["resolution"]
    r = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)}, data={"colour": "red"})
    assert_error(r, 422, "validation_error")


async def test_reconstruct_unknown_method_is_422_listing_valid(client, scan_bytes):
    r = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)}, data={"method": "magic"})
    err = assert_error(r, 422, "unknown_component")
    assert "poisson" in err["details"]["valid"]


async def test_reconstruct_missing_file_and_wrong_content_type(client):
    r = await client.post("/reconstruct", files={"notes": ("n.txt", b"hello")}, data={"method": "poisson"})
    assert_error(r, 422, "missing_file")
    assert_error(await client.post("/reconstruct", data={"method": "poisson"}), 415, "unsupported_media_type")
    assert_error(await client.post("/reconstruct", json={"method": "poisson"}), 415, "unsupported_media_type")


@pytest.mark.parametrize("url", ["http://example.com:99999/h", "http://example.com:nope/h", "http://[::1/h"])
async def test_reconstruct_malformed_callback_url_is_a_422_not_a_500(client, scan_bytes, url):
    r = await client.post(
        "/reconstruct", files={"file": ("scan.xyz", scan_bytes)}, data={"callback_url": url}
    )
    assert_error(r, 422, "invalid_callback_url")


async def test_reconstruct_refuses_a_decompression_bomb_before_the_202(client, settings, sender):
    import io

    import numpy as np

    buf = io.BytesIO()
    np.savez_compressed(buf, points=np.zeros((2_000_000, 3), np.float32))  # 24 MB decoded, kB on the wire
    settings.max_decoded_bytes = 8 * 1024**2
    r = await client.post("/reconstruct", files={"file": ("bomb.npz", buf.getvalue())})
    assert_error(r, 413, "too_large")
    assert sender.sent == []


async def test_reconstruct_private_callback_url_refused(client, scan_bytes):
    r = await client.post(
        "/reconstruct",
        files={"file": ("a.ply", scan_bytes)},
        data={"callback_url": "http://169.254.169.254/latest/meta-data"},
    )
    assert_error(r, 422, "unsafe_callback_url")


async def test_reconstruct_callback_without_a_webhook_secret_is_refused(client, settings, sender, scan_bytes):
    settings.webhook_secret = None
    r = await client.post(
        "/reconstruct",
        files={"file": ("a.ply", scan_bytes)},
        data={"callback_url": "https://example.com/hook"},
    )
    assert_error(r, 422, "webhooks_not_configured")
    assert "C2R3D_WEBHOOK_SECRET" in r.json()["error"]["message"] and sender.sent == []


async def test_reconstruct_body_over_limit_is_413_from_content_length(client):
    r = await client.post("/reconstruct", files={"file": ("big.ply", b"x" * (2 * 1024**2))})
    err = assert_error(r, 413, "upload_too_large")
    assert err["details"]["limit_bytes"] == 1024**2


async def test_reconstruct_chunked_body_over_limit_is_413_before_the_body_is_read(client, settings):
    produced = []
    chunk = b"y" * 65536

    async def body():
        yield b'--B\r\nContent-Disposition: form-data; name="file"; filename="big.ply"\r\n\r\n'
        for _ in range(200):  # 12.5 MiB offered, limit 1 MiB
            produced.append(1)
            yield chunk

    r = await client.post(
        "/reconstruct", content=body(), headers={"Content-Type": "multipart/form-data; boundary=B"}
    )
    assert_error(r, 413, "upload_too_large")
    assert len(produced) < 40  # stopped soon after the limit, not after the whole body
    assert list((settings.data_dir / "incoming").glob("*")) == []  # the partial file is gone


async def test_batches_multipart_creates_one_job_per_file(client, sender, tmp_path):
    files = [
        ("files", (f"s{i}.ply", write_scan(tmp_path / f"s{i}.ply", n=300, seed=i).read_bytes()))
        for i in range(3)
    ]
    r = await client.post(
        "/batches", files=files, data={"method": "poisson", "batch_metadata": '{"shift": "late"}'}
    )
    assert r.status_code == 202, r.text
    batch = r.json()
    assert batch["total"] == 3 and batch["counts"]["queued"] == 3 and batch["metadata"] == {"shift": "late"}
    assert sorted(j["id"] for j in batch["jobs"]) == sorted(sender.sent)
    got = await client.get(f"/batches/{batch['id']}")
    assert got.json()["total"] == 3


async def test_batch_manifest_of_uploads(client, sender, tmp_path):
    ids = []
    for i in range(2):
        data = write_scan(tmp_path / f"m{i}.ply", n=300, seed=i).read_bytes()
        up = (await client.post("/uploads", json={"filename": f"m{i}.ply", "size": len(data)})).json()
        await client.put(f"/uploads/{up['id']}/parts/1", content=data)
        await client.post(f"/uploads/{up['id']}/commit")
        ids.append(up["id"])
    r = await client.post("/batches", json={"items": [{"upload_id": u, "method": "poisson"} for u in ids]})
    assert r.status_code == 202, r.text
    assert r.json()["total"] == 2 and len(sender.sent) == 2


async def test_same_idempotency_key_after_delete_makes_a_new_job(client, sender, scan_bytes):
    headers = {"Idempotency-Key": "retry-after-delete"}
    first = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)}, headers=headers)
    assert first.status_code == 202
    assert (await client.delete(f"/jobs/{first.json()['id']}")).status_code in (200, 204)
    again = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)}, headers=headers)
    assert again.status_code == 202 and again.json()["id"] != first.json()["id"]
    assert (await client.get(f"/jobs/{again.json()['id']}")).status_code == 200
    # the key now belongs to the new job: replayed again, not a third job
    third = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)}, headers=headers)
    assert third.json()["id"] == again.json()["id"] and len(sender.sent) == 2


async def test_a_body_that_is_not_json_is_400_bad_request(client):
    r = await client.post("/uploads", content=b"{not json", headers={"Content-Type": "application/json"})
    err = assert_error(r, 400, "bad_request")
    assert err["details"]["errors"][0]["type"] == "json_invalid"
    assert_error(await client.post("/uploads", json={"filename": "a.ply"}), 422, "validation_error")


async def test_batch_counts_agree_with_the_jobs_it_lists(client, sender, tmp_path, settings):
    from worker import jobs

    files = [
        ("files", (f"s{i}.ply", write_scan(tmp_path / f"s{i}.ply", n=300, seed=i).read_bytes()))
        for i in range(3)
    ]
    batch = (await client.post("/batches", files=files)).json()
    with session_scope(settings.resolved_database_url) as session:  # a worker takes one job
        row = session.scalars(select(jobs.Job).where(jobs.Job.id == batch["jobs"][0]["id"])).one()
        row.status = "running"
        session.commit()
    got = (await client.get(f"/batches/{batch['id']}")).json()
    listed = {}
    for job in got["jobs"]:
        listed[job["status"]] = listed.get(job["status"], 0) + 1
    assert {k: v for k, v in got["counts"].items() if v} == listed == {"queued": 2, "running": 1}
    assert got["total"] == 3


@pytest.mark.parametrize(
    "field,value",
    [("units", "furlong"), ("seed", "-1"), ("metadata", '{"asset": {"id": 7}}'), ("up", "sideways")],
)
async def test_options_the_worker_would_refuse_are_422_before_the_202(
    client, sender, scan_bytes, field, value
):
    r = await client.post("/reconstruct", files={"file": ("part.ply", scan_bytes)}, data={field: value})
    err = assert_error(r, 422, "validation_error")
    assert [e["loc"][-1] for e in err["details"]["errors"]] == [field]
    assert sender.sent == []


async def test_metadata_numbers_and_booleans_are_stored_as_json_text(client, scan_bytes):
    r = await client.post(
        "/reconstruct", files={"file": ("part.ply", scan_bytes)}, data={"metadata": '{"n": 5, "ok": true}'}
    )
    assert r.status_code == 202, r.text
    assert r.json()["metadata"] == {"n": "5", "ok": "true"}


@pytest.mark.parametrize(
    "rows,code",
    [
        ("1 2 3\n", "too_few_points"),
        ("".join(f"{i} {2 * i} {3 * i}\n" for i in range(40)), "collinear_points"),
    ],
)
async def test_a_scan_the_pipeline_cannot_use_is_422_at_submission(client, sender, rows, code):
    r = await client.post("/reconstruct", files={"file": ("line.xyz", rows.encode())})
    assert_error(r, 422, code)
    assert sender.sent == []


async def test_estimate_answers_what_reconstruct_would_and_stores_nothing(client, sender, app, scan_bytes):
    r = await client.post(
        "/estimate", files={"file": ("part.ply", scan_bytes)}, data={"method": "poisson", "resolution": "64"}
    )
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["method"] == "poisson" and body["input"]["format"] == "ply" and body["input"]["points"] == 400
    assert body["input"]["parsed"] is True and body["estimate"]["memory_bytes"] > 0
    assert set(body["limits"]) == {"memory_bytes", "seconds"}
    assert sender.sent == [] and (await client.get("/jobs")).json()["count"] == 0
    assert app.state.store.list("inputs") == [] and app.state.store.list("uploads") == []
    assert not list((app.state.settings.data_dir / "incoming").glob("*"))


async def test_estimate_refuses_what_reconstruct_would_refuse(client, sender, settings, scan_bytes):
    files = {"file": ("part.ply", scan_bytes)}
    assert_error(
        await client.post("/estimate", files=files, data={"method": "nope"}), 422, "unknown_component"
    )
    assert_error(
        await client.post("/estimate", files=files, data={"units": "furlong"}), 422, "validation_error"
    )
    assert_error(await client.post("/estimate", files={"file": ("x.bin", b"\x00" * 64)}), 415)
    settings.worker_memory_bytes = 1024  # no job fits
    err = assert_error(await client.post("/estimate", files=files), 422, "exceeds_worker_capacity")
    assert err["details"]["limits"]["memory_bytes"] == 1024
    assert sender.sent == []


async def test_text_the_job_store_cannot_hold_is_a_422_and_a_file_name_keeps_its_printable_part(
    client, scan_bytes
):
    # PostgreSQL's text refuses NUL: refused at the door, never a 500 from the database
    for data in ({"metadata": '{"asset": "P\\u0000-1"}'}, {"callback_url": "http://example.com/\x00"}):
        r = await client.post("/reconstruct", files={"file": ("scan.ply", scan_bytes)}, data=data)
        assert_error(r, 422, "validation_error")
    r = await client.post("/uploads", json={"filename": "hall\x00.e57", "size": 10})
    assert r.status_code == 201, r.text
    assert r.json()["filename"] == "hall.e57"
    r = await client.post("/reconstruct", files={"file": ("part\x00.ply", scan_bytes)})
    assert r.status_code == 202, r.text
    assert (await client.get("/jobs/ab%00cd")).status_code == 404


async def test_a_form_of_many_unknown_fields_gets_a_422_that_lists_a_few(client, sender, scan_bytes):
    unknown = {f"option_{i}": "1" for i in range(200)}
    r = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)}, data=unknown)
    details = assert_error(r, 422, "validation_error")["details"]
    assert len(details["errors"]) == 20 and details["error_count"] == 200
    assert len(r.content) < 4096 and sender.sent == []


async def test_a_submission_past_the_parse_budget_is_503_with_retry_after_and_stores_nothing(
    app, client, sender, settings, scan_bytes
):
    import threading

    from worker import jobs
    from worker.submit import parse_slot

    busy = settings.model_copy(update={"parse_check_concurrency": 1, "parse_check_wait_seconds": 0.3})
    app.state.settings = busy
    holding, release = threading.Event(), threading.Event()

    def other_parse():
        with parse_slot(busy):
            holding.set()
            release.wait(10)

    other = threading.Thread(target=other_parse)
    other.start()
    try:
        holding.wait(5)
        r = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)})
        err = assert_error(r, 503, "server_busy")
        assert r.headers["retry-after"] == "1" and err["details"]["retry_after"] == 1
    finally:
        release.set()
        other.join()
    with session_scope(settings.resolved_database_url) as session:
        assert session.scalars(select(jobs.Job)).all() == []
    assert list((settings.data_dir / "incoming").glob("*")) == [] and sender.sent == []
    # the slot is free again: the same request is accepted
    assert (await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)})).status_code == 202


async def committed_upload(client, data: bytes, name: str = "s.ply") -> str:
    upload = (await client.post("/uploads", json={"filename": name, "size": len(data)})).json()
    await client.put(f"/uploads/{upload['id']}/parts/1", content=data)
    assert (await client.post(f"/uploads/{upload['id']}/commit")).status_code == 200
    return upload["id"]


async def test_batch_manifests_empty_huge_or_partly_bad_are_refused_whole_with_short_bodies(
    client, sender, settings, tmp_path
):
    from worker import jobs

    good = await committed_upload(client, write_scan(tmp_path / "s.ply", n=300).read_bytes())
    assert_error(await client.post("/batches", json={"items": []}), 422, "validation_error")
    huge = await client.post("/batches", json={"items": [{"upload_id": good}] * 5000})
    assert_error(huge, 422, "validation_error")
    assert len(huge.content) < 4096
    rows = [{"upload_id": good, "method": "poisson"}, {"upload_id": good, "method": "no-such-method"}]
    assert (await client.post("/batches", json={"items": rows})).status_code == 422
    missing = [{"upload_id": good}, {"upload_id": "0" * 32}]
    assert_error(await client.post("/batches", json={"items": missing}), 404, "upload_not_found")
    bad_option = [{"upload_id": good}, {"upload_id": good, "resolution": 10**6}]
    err = assert_error(await client.post("/batches", json={"items": bad_option}), 422, "validation_error")
    assert err["details"]["errors"][0]["loc"][:2] == ["items", "1"]  # names the bad row
    with session_scope(settings.resolved_database_url) as session:  # refused whole: no job from any row
        assert session.scalars(select(jobs.Job)).all() == [] and sender.sent == []
    # the same upload twice (two methods on one scan) is two jobs
    twice = [{"upload_id": good, "method": "poisson"}, {"upload_id": good, "method": "poisson"}]
    r = await client.post("/batches", json={"items": twice})
    assert r.status_code == 202 and r.json()["total"] == 2 and len(set(sender.sent)) == 2


async def test_a_json_body_past_its_limit_is_413_before_it_is_read_whole(client, sender):
    from service.uploads import MAX_JSON_BODY_BYTES

    padding = "x" * (MAX_JSON_BODY_BYTES + 1)
    r = await client.post(
        "/batches",
        content=f'{{"items": [], "metadata": {{"a": "{padding}"}}}}',
        headers={"Content-Type": "application/json"},
    )
    assert_error(r, 413, "upload_too_large")
    assert sender.sent == []
