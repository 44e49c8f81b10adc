"""S3ArtifactStore against a real S3-compatible HTTP server (moto's ThreadedMotoServer on loopback)."""

from __future__ import annotations

import hashlib
import io
import uuid

import boto3
import httpx
import pytest
import trimesh

from models.errors import InvalidInput
from tests.worker.helpers import free_port, standin_reconstruct, write_scan
from worker.artifacts import LocalArtifactStore, attempt_prefix, job_prefix
from worker.artifacts_s3 import S3ArtifactStore, parse_s3_url
from worker.settings import Settings
from worker.stores import get_store

moto_server = pytest.importorskip("moto.server")

CREDS = {"aws_access_key_id": "testing", "aws_secret_access_key": "testing", "region_name": "us-east-1"}


@pytest.fixture(scope="module")
def endpoint():
    port = free_port()
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    yield f"http://127.0.0.1:{port}"
    server.stop()


@pytest.fixture
def store(endpoint, tmp_path):
    client = boto3.client("s3", endpoint_url=endpoint, **CREDS)
    bucket = f"b-{uuid.uuid4().hex[:12]}"
    client.create_bucket(Bucket=bucket)
    return S3ArtifactStore(bucket, "c2r3d/test", cache_dir=tmp_path / "cache", client=client)


def test_s3_put_read_stat_etag_metadata(store):
    data = b"0123456789" * 1000
    size, sha = store.put_bytes("jobs/j1/attempts/001-a/mesh.glb", data)
    assert (size, sha) == (len(data), hashlib.sha256(data).hexdigest())
    assert store.stat("jobs/j1/attempts/001-a/mesh.glb") == (size, sha)
    head = store.client.head_object(Bucket=store.bucket, Key="c2r3d/test/jobs/j1/attempts/001-a/mesh.glb")
    assert head["Metadata"]["sha256"] == sha  # the ETag the API serves is stored with the object
    assert store.open("jobs/j1/attempts/001-a/mesh.glb").read() == data
    assert store.exists("jobs/j1/attempts/001-a/mesh.glb") and not store.exists("jobs/j1/nothing")
    assert store.local_path("jobs/j1/attempts/001-a/mesh.glb").read_bytes() == data


def test_s3_put_file_move_and_stream_match_local_digests(store, tmp_path):
    src = tmp_path / "scan.ply"
    src.write_bytes(b"ply\n" + bytes(range(256)) * 50)
    expected = hashlib.sha256(src.read_bytes()).hexdigest()
    assert store.put_file("inputs/j1/scan.ply", src, move=True)[1] == expected
    assert not src.exists()
    local = LocalArtifactStore(tmp_path / "local")
    chunks = [b"a" * 10, b"b" * 20]
    assert store.put_stream("inputs/j2/x.ply", chunks) == local.put_stream("inputs/j2/x.ply", chunks)


def test_s3_iter_range_is_the_slice(store):
    data = bytes(range(256)) * 40
    store.put_bytes("jobs/j1/a/blob.bin", data)
    assert b"".join(store.iter_range("jobs/j1/a/blob.bin", 100, 300)) == data[100:300]
    assert b"".join(store.iter_range("jobs/j1/a/blob.bin", 5000)) == data[5000:]
    assert b"".join(store.iter_range("jobs/j1/a/blob.bin")) == data


def test_s3_list_and_delete_prefix_remove_only_that_job(store):
    for key in ("jobs/j1/attempts/001-a/mesh.glb", "jobs/j1/stages/cloud.npz", "jobs/j10/mesh.glb"):
        store.put_bytes(key, b"x")
    assert store.list("jobs/j1") == ["jobs/j1/attempts/001-a/mesh.glb", "jobs/j1/stages/cloud.npz"]
    store.delete_prefix(job_prefix("j1"))
    assert store.list("jobs/j1") == []
    assert store.list("jobs/j10") == ["jobs/j10/mesh.glb"]  # a sibling sharing the name's start stays


def test_s3_publish_writes_manifest_last_and_duplicate_attempt_never_mixes(store):
    first, second = attempt_prefix("j1", 1, "owner-a"), attempt_prefix("j1", 2, "owner-b")
    store.put_bytes(f"{first}/mesh.glb", b"A-mesh")
    store.put_bytes(f"{first}/metrics.json", b"A-metrics")
    store.put_bytes(f"{second}/mesh.glb", b"B-mesh")
    store.put_bytes(f"{second}/preview.png", b"B-preview")
    final = "jobs/j1/published"
    assert store.read_manifest(final) is None  # nothing visible before publishing
    manifest = store.publish(first, final)
    assert sorted(manifest) == ["mesh.glb", "metrics.json"]
    assert manifest["mesh.glb"]["sha256"] == hashlib.sha256(b"A-mesh").hexdigest()
    assert store.publish(second, final) == manifest  # the late duplicate copies nothing
    assert store.read_manifest(final) == manifest
    assert b"".join(store.iter_range(f"{final}/mesh.glb")) == b"A-mesh"
    assert not store.exists(f"{final}/preview.png")


def test_s3_uploads_stay_in_local_staging(store):
    path = store.local_path("uploads/u1/parts/1")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"part")
    assert store.list("uploads/u1/parts") == ["uploads/u1/parts/1"]
    assert store.client.list_objects_v2(Bucket=store.bucket).get("KeyCount", 0) == 0
    store.delete_prefix("uploads/u1/parts")
    assert not path.exists()


def test_s3_bad_key_is_invalid_input(store):
    with pytest.raises(InvalidInput) as info:
        store.put_bytes("../escape", b"x")
    assert info.value.code == "invalid_key"


def test_get_store_selects_backend_from_settings(endpoint, tmp_path, monkeypatch):
    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "testing")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "testing")
    assert isinstance(get_store(tmp_path, Settings(data_dir=tmp_path)), LocalArtifactStore)
    settings = Settings(
        data_dir=tmp_path, artifact_url="s3://bkt/pre/fix", s3_endpoint_url=endpoint, s3_region="us-east-1"
    )
    s3 = get_store(tmp_path, settings)
    assert isinstance(s3, S3ArtifactStore) and (s3.bucket, s3.prefix) == ("bkt", "pre/fix")
    s3.client.create_bucket(Bucket="bkt")
    s3.check()
    assert parse_s3_url("s3://b") == ("b", "")
    with pytest.raises(InvalidInput):
        parse_s3_url("http://b/x")


@pytest.fixture
def anyio_backend():
    return "asyncio"


@pytest.mark.anyio
async def test_app_downloads_artifact_with_range_from_s3(store, tmp_path):
    from service.app import create_app
    from worker.db import dispose_all, init_db
    from worker.runner import run_job

    settings = Settings(data_dir=tmp_path / "data", max_upload_bytes=1024**2, rate_limit_per_minute=1000)
    init_db(settings.resolved_database_url)
    sent = []
    app = create_app(settings, sender=sent.append)
    app.state.store = store  # the whole path (submit, runner, route) on the S3 backend
    try:
        transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 5555))
        async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as client:
            data = write_scan(tmp_path / "scan.ply", n=300).read_bytes()
            job = (await client.post("/reconstruct", files={"file": ("a.ply", data)})).json()
            assert store.list(f"inputs/{job['id']}")  # the input went to the bucket
            run_job(sent[0], settings=settings, store=store, reconstruct=standin_reconstruct)
            url = f"/jobs/{job['id']}/artifacts/mesh.glb"
            full = await client.get(url)
            assert full.status_code == 200 and full.headers["content-type"] == "model/gltf-binary"
            assert len(trimesh.load(io.BytesIO(full.content), file_type="glb", force="mesh").faces) == 12
            assert full.headers["etag"] == f'"{hashlib.sha256(full.content).hexdigest()}"'
            part = await client.get(url, headers={"Range": "bytes=5-14"})
            assert part.status_code == 206 and part.content == full.content[5:15]
            assert part.headers["content-range"] == f"bytes 5-14/{len(full.content)}"
            cached = await client.get(url, headers={"If-None-Match": full.headers["etag"]})
            assert cached.status_code == 304
            bad = await client.get(url, headers={"Range": f"bytes={len(full.content) + 10}-"})
            assert bad.status_code == 416
            assert (await client.delete(f"/jobs/{job['id']}")).status_code == 204
            assert store.list(job_prefix(job["id"])) == [] and store.list(f"inputs/{job['id']}") == []
    finally:
        dispose_all()


def test_run_job_on_s3_resumes_after_a_kill_and_publishes_with_the_manifest_last(
    store, tmp_path, monkeypatch
):
    import time

    from sqlalchemy import update

    from worker import jobs, outputs, runner
    from worker.artifacts import MANIFEST
    from worker.db import dispose_all, init_db, session_scope

    settings = Settings(data_dir=tmp_path / "data", stage_cache_min_seconds=0.0)
    init_db(settings.resolved_database_url)
    store.put_file("inputs/j/scan.ply", write_scan(tmp_path / "scan.ply", n=300))
    with session_scope(settings.resolved_database_url) as s:
        job_id = jobs.create_job(
            s, tenant="t", method="poisson", input_key="inputs/j/scan.ply", input_format="ply", max_attempts=2
        ).id
    calls, export = [], outputs.export

    class Killed(BaseException):
        pass

    def export_once_then_die(*args, **kwargs):  # the worker dies in the write stage, once
        calls.append("export")
        if len(calls) == 1:
            raise Killed
        return export(*args, **kwargs)

    pipeline = []

    def reconstruct(cloud, options, progress):
        pipeline.append(len(cloud))
        return standin_reconstruct(cloud, options, progress)

    monkeypatch.setattr(outputs, "export", export_once_then_die)
    try:
        with pytest.raises(Killed):
            runner.run_job(job_id, settings=settings, store=store, reconstruct=reconstruct)
        saved = [k for k in store.list(f"jobs/{job_id}/attempts") if k.endswith("result.npz")]
        assert len(saved) == 1  # the reconstruct stage's output is in the bucket
        with session_scope(settings.resolved_database_url) as s:
            s.execute(update(jobs.Job).where(jobs.Job.id == job_id).values(lease_expires_at=time.time() - 1))
        assert runner.run_job(job_id, settings=settings, store=store, reconstruct=reconstruct) == "succeeded"
        with session_scope(settings.resolved_database_url) as s:
            job = jobs.get_job(s, None, job_id)
        assert pipeline == [300] and job.timings["resumed_stages"] == ["load", "reconstruct"]
        (published,) = {a["key"].rsplit("/", 1)[0] for a in job.artifacts.values()}
        manifest = store.read_manifest(published)
        assert {n: (m["key"], m["sha256"]) for n, m in manifest.items()} == {
            n: (a["key"], a["sha256"]) for n, a in job.artifacts.items()
        }
        # the attempts are gone: what is left is the published set and its manifest
        expected = sorted([*(m["key"] for m in manifest.values()), f"{published}/{MANIFEST}"])
        assert store.list(f"jobs/{job_id}") == expected
        body = store.open(job.artifacts["mesh.glb"]["key"]).read()
        assert hashlib.sha256(body).hexdigest() == job.artifacts["mesh.glb"]["sha256"]
    finally:
        dispose_all()
