from __future__ import annotations

import pytest
from sqlalchemy import text

from service.health import check_schema
from tests.service.conftest import assert_error
from tests.worker.helpers import write_scan
from worker import db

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
    assert set(r.json()["checks"]) == {"database", "schema", "broker", "storage", "weights"}
    assert r.json()["checks"]["schema"] == {"ok": True, "detail": f"at {db.head_revision()} (head)"}


async def test_readyz_reports_a_schema_behind_the_code_as_503(app, client, settings, tmp_path):
    behind = settings.model_copy(update={"database_url": f"sqlite:///{tmp_path / 'old.sqlite3'}"})
    db.upgrade(behind.resolved_database_url, "0001")  # a job store no worker has migrated yet
    app.state.settings = behind
    err = assert_error(await client.get("/readyz"), 503, "not_ready")
    detail = err["details"]["checks"]["schema"]
    assert "at 0001" in detail and f"needs {db.head_revision()}" in detail and "c2r3d db upgrade" in detail
    assert "database" not in err["details"]["checks"]  # reachable: only its schema is behind

    db.upgrade(behind.resolved_database_url)
    assert check_schema(behind) == f"at {db.head_revision()} (head)"


def test_a_schema_newer_than_the_code_is_ready_and_says_so(settings):
    # what a rolling upgrade leaves: newer workers migrated the store before this API was replaced
    with db.get_engine(settings.resolved_database_url).begin() as connection:
        connection.execute(text("UPDATE alembic_version SET version_num = '9999'"))
    assert check_schema(settings) == f"at 9999, newer than this code's head {db.head_revision()}"


def test_an_unversioned_job_store_is_not_ready(settings, tmp_path):
    empty = settings.model_copy(update={"database_url": f"sqlite:///{tmp_path / 'empty.sqlite3'}"})
    with pytest.raises(db.SchemaOutdated, match="no revision"):
        check_schema(empty)


async def test_metrics_exposes_jobs_by_state_and_stage_seconds(client, sender, tmp_path):
    data = write_scan(tmp_path / "s.ply", n=300).read_bytes()
    job = (await client.post("/reconstruct", files={"file": ("a.ply", data)})).json()
    await client.post("/reconstruct", files={"file": ("b.ply", data)})
    sender.run(job["id"])
    text = (await client.get("/metrics")).text
    assert 'c2r3d_jobs{state="succeeded"} 1.0' in text and 'c2r3d_jobs{state="queued"} 1.0' in text
    assert "c2r3d_queue_depth 1.0" in text
    assert 'c2r3d_recent_stage_jobs{stage="reconstruct"} 1.0' in text
    assert 'c2r3d_recent_stage_seconds{stage="reconstruct"}' in text
    # the job's whole duration, cumulative: one succeeded job in the +Inf bucket
    assert 'c2r3d_job_duration_seconds_bucket{le="+Inf",status="succeeded"} 1.0' in text
    assert 'c2r3d_job_duration_seconds_count{status="succeeded"} 1.0' in text
    assert 'c2r3d_http_requests_total{method="POST",route="/reconstruct",status="202"} 2.0' in text


async def test_request_latency_is_a_cumulative_histogram_with_buckets(client):
    for _ in range(3):
        await client.get("/healthz")
    text = (await client.get("/metrics")).text
    series = 'c2r3d_http_request_duration_seconds_bucket{le="+Inf",method="GET",route="/healthz"}'
    assert f"{series} 3.0" in text
    assert 'c2r3d_http_request_duration_seconds_bucket{le="0.005",method="GET",route="/healthz"}' in text
    await client.get("/healthz")
    assert f"{series} 4.0" in (await client.get("/metrics")).text  # counts only grow


async def test_made_up_http_methods_and_paths_add_no_metric_series(client):
    before = (await client.get("/metrics")).text
    for k in range(30):
        await client.request(f"BREW{k}", "/healthz")
        await client.get(f"/no/such/path/{k}")
    text = (await client.get("/metrics")).text
    assert "BREW" not in text and "/no/such/path" not in text
    series = [line for line in text.splitlines() if line.startswith("c2r3d_http_requests_total")]
    assert (
        len(series)
        <= len([line for line in before.splitlines() if line.startswith("c2r3d_http_requests_total")]) + 4
    )


async def test_methods_lists_registry_with_option_schemas(client):
    body = (await client.get("/methods")).json()
    names = [m["name"] for m in body["data"]]
    assert "poisson" in names and body["count"] == len(names)
    assert "resolution" in body["data"][0]["options"]["properties"]


async def test_methods_show_each_method_only_the_options_it_takes(client):
    options = {
        m["name"]: m["options"].get("properties", {}) for m in (await client.get("/methods")).json()["data"]
    }
    assert set(options["alpha"]) == set()  # alpha shapes have no grid and no network
    assert set(options["poisson"]) == {"resolution"}
    assert set(options["c2r3d-nocomplete"]) == {"resolution", "views", "anchor"}
    assert set(options["c2r3d"]) == {"resolution", "views", "anchor", "completion"}
    assert options["c2r3d"]["resolution"]["maximum"] == 512
    assert options["c2r3d"]["completion"]["enum"] == ["auto", "on", "off"]


async def test_methods_lists_the_methods_this_process_cannot_run(client, monkeypatch):
    import importlib.util

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "open3d" else real_find_spec(name, *a)
    )
    body = (await client.get("/methods")).json()
    assert {m["method"] for m in body["unavailable"]} == {"poisson", "poisson-hull", "ball-pivoting", "alpha"}
    assert body["unavailable"][0]["reason"] == "open3d is not installed"
    assert "poisson" in [m["name"] for m in body["data"]]  # listed still: a worker may have it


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


def test_weights_check_loads_the_default_methods_weights(settings, monkeypatch):
    from dataclasses import replace

    from models.errors import WeightsUnavailable
    from models.pipeline import DEFAULT_METHOD, get_method
    from service import health

    assert health.check_weights(settings).endswith(f"default {DEFAULT_METHOD} ready")

    def missing():
        raise WeightsUnavailable("grid prior weights missing in /nowhere")

    broken = replace(get_method(DEFAULT_METHOD), ready=missing)
    monkeypatch.setattr("models.pipeline.get_method", lambda name: broken)
    assert "cannot run" in health.check_weights(settings)
    with pytest.raises(WeightsUnavailable):
        health.check_weights(settings.model_copy(update={"require_weights": True}))


async def test_openapi_declares_the_key_schemes_readable_ids_and_the_method_enum(client):
    from models.registry import METHODS

    spec = (await client.get("/openapi.json")).json()
    schemes = spec["components"]["securitySchemes"]
    assert schemes["ApiKeyHeader"] == {"type": "apiKey", "in": "header", "name": "X-API-Key"}
    assert schemes["BearerKey"]["scheme"] == "bearer"
    assert {"ApiKeyHeader": []} in spec["security"]
    ids = [op["operationId"] for ops in spec["paths"].values() for op in ops.values()]
    assert len(ids) == len(set(ids)) and {"reconstruct", "get_job", "get_artifact", "head_artifact"} <= set(
        ids
    )
    body = spec["paths"]["/reconstruct"]["post"]["requestBody"]["content"]["multipart/form-data"]["schema"]
    assert body["properties"]["method"]["enum"] == list(METHODS)


async def test_methods_names_the_default_the_web_page_pre_selects(client):
    from models.pipeline import DEFAULT_METHOD

    listing = (await client.get("/methods")).json()
    assert listing["default"] == DEFAULT_METHOD
    assert DEFAULT_METHOD in {m["name"] for m in listing["data"]}


async def test_the_metrics_schema_is_served_published_and_fits_a_real_job(client, sender, tmp_path):
    import json
    from pathlib import Path

    import jsonschema

    served = (await client.get("/schemas/metrics.json")).json()
    section = (await client.get("/schemas/pipeline-metrics.json")).json()
    docs = Path(__file__).parents[3] / "docs" / "schemas"
    # the published copies are these schemas (scripts/write_schemas.py writes them)
    assert served == json.loads((docs / "job-metrics.schema.json").read_text())
    assert section == json.loads((docs / "metrics.schema.json").read_text())
    from models.reconstruct import reconstruct

    data = write_scan(tmp_path / "s.ply", n=300).read_bytes()
    form = {"method": "implicit-hoppe", "resolution": "32"}
    job = (await client.post("/reconstruct", files={"file": ("a.ply", data)}, data=form)).json()
    sender.run(job["id"], reconstruct=reconstruct)  # the real pipeline, whose metrics the schema describes
    metrics = (await client.get(f"/jobs/{job['id']}/artifacts/metrics.json")).json()
    jsonschema.validate(metrics, served)
    jsonschema.validate(metrics["metrics"], section)
    assert next(iter(metrics)) == "summary" and next(iter(metrics["metrics"])) == "summary"


async def test_metrics_are_for_the_operator_never_a_tenant_key(app, client, remote_client, settings):
    from worker import tenants
    from worker.db import session_scope

    assert (await client.get("/metrics")).status_code == 200  # key-less local use: the quickstart
    assert_error(await remote_client.get("/metrics"), 401, "unauthorized")
    with session_scope(settings.resolved_database_url) as session:
        key = tenants.create_key(session, "alpha")
        session.commit()
    tenant_key = {"Authorization": f"Bearer {key}"}
    # once keys exist key-less access ends, and a tenant's key does not open every tenant's figures
    assert_error(await client.get("/metrics"), 401, "unauthorized")
    assert_error(await client.get("/metrics", headers=tenant_key), 401, "unauthorized")
    app.state.settings = settings.model_copy(update={"metrics_token": "scrape-token"})
    scraper = {"Authorization": "Bearer scrape-token"}
    assert (await remote_client.get("/metrics", headers=scraper)).status_code == 200
    assert_error(await client.get("/metrics", headers=tenant_key), 401, "unauthorized")
    assert_error(await client.get("/metrics", headers={"Authorization": "Bearer wrong"}), 401, "unauthorized")
