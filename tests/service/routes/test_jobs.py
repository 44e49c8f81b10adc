"""GET/list/cancel/restart/delete jobs, tenant scoping and API keys through the ASGI app."""

from __future__ import annotations

import pytest

from tests.service.conftest import assert_error
from tests.worker.helpers import write_scan
from worker import tenants
from worker.db import session_scope

pytestmark = pytest.mark.anyio


@pytest.fixture
def scan_bytes(tmp_path):
    return write_scan(tmp_path / "scan.ply", n=300).read_bytes()


async def submit(client, scan_bytes, headers=None, **data):
    r = await client.post(
        "/reconstruct", files={"file": ("a.ply", scan_bytes)}, data=data, headers=headers or {}
    )
    assert r.status_code == 202, r.text
    return r.json()


def new_key(settings, tenant):
    with session_scope(settings.resolved_database_url) as s:
        return tenants.create_key(s, tenant)


async def test_get_job_after_run_shows_succeeded_with_artifact_links(client, sender, scan_bytes):
    job = await submit(client, scan_bytes)
    sender.run(job["id"])
    got = (await client.get(f"/jobs/{job['id']}")).json()
    assert got["status"] == "succeeded" and got["progress"] == 1.0
    assert {a["name"] for a in got["artifacts"]} == {"mesh.glb", "mesh.ply", "metrics.json", "preview.png"}
    assert got["links"]["mesh.glb"] == f"/jobs/{job['id']}/artifacts/mesh.glb"


async def test_get_job_unknown_id_returns_404(client):
    assert_error(await client.get("/jobs/nope"), 404, "job_not_found")


async def test_list_jobs_filters_by_status_and_metadata_with_cursor(client, sender, scan_bytes):
    ids = [(await submit(client, scan_bytes, metadata=f'{{"station": "S{i % 2}"}}'))["id"] for i in range(3)]
    sender.run(ids[0])
    page = (await client.get("/jobs", params={"limit": 2})).json()
    assert page["count"] == 2 and page["next_cursor"]
    rest = (await client.get("/jobs", params={"limit": 2, "cursor": page["next_cursor"]})).json()
    assert [j["id"] for j in page["data"] + rest["data"]] == ids[::-1] and rest["next_cursor"] is None
    done = (await client.get("/jobs", params={"status": "succeeded"})).json()
    assert [j["id"] for j in done["data"]] == [ids[0]]
    s0 = (await client.get("/jobs", params={"metadata": "station:S0"})).json()
    assert sorted(j["id"] for j in s0["data"]) == sorted([ids[0], ids[2]])
    assert_error(await client.get("/jobs", params={"status": "bogus"}), 422, "validation_error")
    assert_error(await client.get("/jobs", params={"cursor": "!!"}), 422, "invalid_cursor")


async def test_list_jobs_refuses_cursors_and_filter_keys_that_are_not_ours_with_a_4xx(client):
    import base64

    huge = base64.urlsafe_b64encode(str(10**30).encode()).decode().rstrip("=")
    negative = base64.urlsafe_b64encode(b"-5").decode().rstrip("=")
    for cursor in (huge, negative):
        assert_error(await client.get("/jobs", params={"cursor": cursor}), 422, "invalid_cursor")
    for key in ('st"ation', "a'b", "x" * 65, "a b"):
        assert_error(await client.get("/jobs", params={"metadata": f"{key}:v"}), 422, "invalid_filter")


async def test_cancel_queued_job_then_cancel_again_conflicts(client, sender, scan_bytes):
    job = await submit(client, scan_bytes)
    r = await client.post(f"/jobs/{job['id']}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert sender.run(job["id"]) is None  # the task arrives later and does nothing
    assert_error(await client.post(f"/jobs/{job['id']}/cancel"), 409, "job_state_conflict")


async def test_restart_failed_job_with_new_options(client, sender, scan_bytes):
    job = await submit(client, scan_bytes)

    def failing(cloud, options, progress):
        from models.errors import ReconstructionFailed

        raise ReconstructionFailed("no surface")

    sender.run(job["id"], reconstruct=failing)
    failed = (await client.get(f"/jobs/{job['id']}")).json()
    assert failed["status"] == "failed" and failed["error"]["code"] == "reconstruction_failed"
    r = await client.post(f"/jobs/{job['id']}/restart", json={"resolution": 32})
    assert r.status_code == 202 and r.json()["status"] == "queued" and r.json()["options"]["resolution"] == 32
    assert sender.sent == [job["id"], job["id"]]
    sender.run(job["id"])
    assert (await client.get(f"/jobs/{job['id']}")).json()["status"] == "succeeded"


async def test_restart_changes_scene_options_validated_as_reconstruct(client, sender, scan_bytes, settings):
    job = await submit(client, scan_bytes, crop="-100,-100,-100,100,100,100", remove_floor="true")
    sender.run(job["id"])
    url = f"/jobs/{job['id']}/restart"
    # the same rules as POST /reconstruct, on the stored options merged with the changes
    assert_error(await client.post(url, json={"crop_box": "0,0,0,1,1,1"}), 422)  # crop and crop_box
    assert_error(await client.post(url, json={"remove_walls": True, "remove_floor": False}), 422)
    assert_error(await client.post(url, json={"roi": "1,2"}), 422)
    assert_error(await client.post(url, json={"mode": "some"}), 422)
    settings.worker_memory_bytes = 600 * 1024**2  # the pre-flight estimate runs on the new options too
    assert_error(await client.post(url, json={"resolution": 512}), 422, "exceeds_worker_capacity")
    settings.worker_memory_bytes = 8 * 1024**3
    # a region that keeps none of the stored scan, found by reading it again as at submission
    far = {"crop": None, "roi": "1000,1000,1000,1"}
    assert_error(await client.post(url, json=far), 422, "empty_region")
    assert (await client.get(f"/jobs/{job['id']}")).json()["status"] == "succeeded"  # untouched

    r = await client.post(url, json={"crop": None, "roi": [0, 0, 0, 80], "mode": "largest", "detail": 5.0})
    assert r.status_code == 202, r.text
    options = r.json()["options"]
    assert "crop" not in options and options["roi"] == [0.0, 0.0, 0.0, 80.0]
    assert (options["mode"], options["detail"], options["remove_floor"]) == ("largest", 5.0, True)
    sender.run(job["id"])
    assert (await client.get(f"/jobs/{job['id']}")).json()["status"] == "succeeded"
    # back to the defaults: a scene option at its default is not stored, as on /reconstruct
    r = await client.post(url, json={"roi": None, "mode": "single", "remove_floor": False, "detail": None})
    assert r.status_code == 202, r.text
    assert not {"roi", "mode", "remove_floor", "detail"} & set(r.json()["options"])


async def test_delete_job_removes_row_and_files(client, sender, scan_bytes, settings):
    job = await submit(client, scan_bytes)
    sender.run(job["id"])
    r = await client.delete(f"/jobs/{job['id']}")
    assert r.status_code == 204
    assert_error(await client.get(f"/jobs/{job['id']}"), 404)
    assert not (settings.resolved_artifact_root / "jobs" / job["id"]).exists()
    assert not (settings.resolved_artifact_root / "inputs" / job["id"]).exists()


async def test_remote_client_without_key_is_401(remote_client):
    r = await remote_client.get("/jobs")
    assert_error(r, 401, "unauthorized")
    assert r.headers["www-authenticate"] == "Bearer"


async def test_loopback_needs_a_key_once_one_exists(client, settings):
    assert (await client.get("/jobs")).status_code == 200
    key = new_key(settings, "acme")
    assert_error(await client.get("/jobs"), 401)
    assert (await client.get("/jobs", headers={"Authorization": f"Bearer {key}"})).status_code == 200
    assert (await client.get("/jobs", headers={"X-API-Key": key})).status_code == 200
    assert_error(await client.get("/jobs", headers={"X-API-Key": key + "x"}), 401)


async def test_other_tenants_job_answers_404(remote_client, settings, scan_bytes):
    acme, globex = new_key(settings, "acme"), new_key(settings, "globex")
    job = await submit(remote_client, scan_bytes, headers={"X-API-Key": acme})
    for method, path in [("GET", ""), ("POST", "/cancel"), ("DELETE", ""), ("GET", "/artifacts/mesh.glb")]:
        r = await remote_client.request(method, f"/jobs/{job['id']}{path}", headers={"X-API-Key": globex})
        assert_error(r, 404, "job_not_found")
    listed = (await remote_client.get("/jobs", headers={"X-API-Key": globex})).json()
    assert listed["count"] == 0
    assert (await remote_client.get(f"/jobs/{job['id']}", headers={"X-API-Key": acme})).status_code == 200


async def test_rate_limit_answers_429_with_retry_after(app, client, scan_bytes):
    app.state.rate_limiter.per_minute = 1
    await submit(client, scan_bytes)
    r = await client.post("/reconstruct", files={"file": ("a.ply", scan_bytes)})
    assert_error(r, 429, "rate_limited")
    assert int(r.headers["retry-after"]) >= 1
