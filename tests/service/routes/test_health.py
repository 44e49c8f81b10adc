from __future__ import annotations

import pytest

from tests.service.conftest import assert_error
from tests.worker.helpers import write_scan

pytestmark = pytest.mark.anyio


async def test_healthz_ok(client):
    assert (await client.get("/healthz")).json() == {"status": "ok"}


async def test_readyz_reports_broker_down_as_503(app, client, settings):
    app.state.settings = settings.model_copy(update={"broker_url": "redis://127.0.0.1:1/0"})
    err = assert_error(await client.get("/readyz"), 503, "not_ready")
    assert "broker" in err["details"]["checks"] and "database" not in err["details"]["checks"]


@pytest.mark.integration
async def test_readyz_ready_with_the_machines_redis(app, client, settings):
    app.state.settings = settings.model_copy(update={"broker_url": "redis://127.0.0.1:6379/9"})
    r = await client.get("/readyz")
    assert r.status_code == 200, r.text
    assert set(r.json()["checks"]) == {"database", "broker", "storage", "weights"}


async def test_metrics_exposes_jobs_by_state_and_stage_seconds(client, sender, tmp_path):
    data = write_scan(tmp_path / "s.ply", n=300).read_bytes()
    job = (await client.post("/reconstruct", files={"file": ("a.ply", data)})).json()
    await client.post("/reconstruct", files={"file": ("b.ply", data)})
    sender.run(job["id"])
    text = (await client.get("/metrics")).text
    assert 'c2r3d_jobs{state="succeeded"} 1.0' in text and 'c2r3d_jobs{state="queued"} 1.0' in text
    assert "c2r3d_queue_depth 1.0" in text
    assert 'c2r3d_stage_seconds_count{stage="reconstruct"} 1.0' in text
    assert 'c2r3d_http_requests_total{method="POST",route="/reconstruct",status="202"} 2.0' in text


async def test_methods_lists_registry_with_option_schemas(client):
    body = (await client.get("/methods")).json()
    names = [m["name"] for m in body["data"]]
    assert "poisson" in names and body["count"] == len(names)
    assert "resolution" in body["data"][0]["options"]["properties"]


async def test_unknown_route_and_wrong_method_use_the_error_shape(client):
    assert_error(await client.get("/nope"), 404, "not_found")
    assert_error(await client.put("/jobs"), 405, "method_not_allowed")


async def test_openapi_documents_every_call_with_examples(client):
    spec = (await client.get("/openapi.json")).json()
    for path in [
        "/reconstruct",
        "/batches",
        "/jobs",
        "/jobs/{job_id}",
        "/batches/{batch_id}",
        "/jobs/{job_id}/artifacts/{name}",
        "/jobs/{job_id}/cancel",
        "/healthz",
        "/readyz",
        "/metrics",
        "/methods",
        "/uploads",
    ]:
        assert path in spec["paths"], path
    body = spec["paths"]["/reconstruct"]["post"]["requestBody"]["content"]["multipart/form-data"]["schema"]
    assert {"file", "method", "resolution", "callback_url"} <= set(body["properties"])
    assert "422" in spec["paths"]["/reconstruct"]["post"]["responses"]
