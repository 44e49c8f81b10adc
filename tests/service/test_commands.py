"""The service commands of the CLI against a real uvicorn server in this process (jobs are run by
the test's sender with a stand-in reconstruction, so no broker is needed).
"""

from __future__ import annotations

import hashlib
import json
import socket
import threading
import time

import pytest
import trimesh
import uvicorn
from typer.testing import CliRunner

from service.app import create_app
from service.cli import app as cli
from tests.worker.helpers import standin_reconstruct, write_scan
from worker.artifacts import LocalArtifactStore
from worker.db import dispose_all, init_db
from worker.runner import run_job
from worker.settings import Settings


@pytest.fixture
def server(tmp_path):
    settings = Settings(data_dir=tmp_path / "data", lease_seconds=5)
    init_db(settings.resolved_database_url)
    store = LocalArtifactStore(settings.resolved_artifact_root)

    def send(job_id: str) -> None:  # run the job a moment later, as a worker would
        threading.Timer(
            0.2,
            run_job,
            args=(job_id,),
            kwargs={"settings": settings, "store": store, "reconstruct": standin_reconstruct},
        ).start()

    # the server gets a socket bound here: no window in which another process can take its port
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(create_app(settings, sender=send), host="127.0.0.1", port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}", settings
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()
        dispose_all()


def test_submit_wait_downloads_the_mesh(server, tmp_path):
    url, _ = server
    scan = write_scan(tmp_path / "part.ply", n=300)
    result = CliRunner().invoke(
        cli, ["submit", str(scan), "--server", url, "--wait", "--out", str(tmp_path / "m.glb")]
    )
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["status"] == "succeeded"
    assert len(trimesh.load(tmp_path / "m.glb", force="mesh").faces) == 12


def test_submit_batch_sends_every_file_of_the_directory(server, tmp_path):
    url, _ = server
    folder = tmp_path / "scans"
    folder.mkdir()
    for i in range(3):
        write_scan(folder / f"s{i}.ply", n=300, seed=i)
    result = CliRunner().invoke(cli, ["submit-batch", str(folder), "--server", url, "--pattern", "*.ply"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["total"] == 3


def test_keys_create_then_submit_without_key_fails_with_the_error_code(server, tmp_path):
    url, settings = server
    created = CliRunner().invoke(
        cli, ["keys", "create", "--tenant", "acme", "--data-dir", str(settings.data_dir)]
    )
    assert created.exit_code == 0 and created.stdout.strip().startswith("c2r3d_")
    scan = write_scan(tmp_path / "p.ply", n=300)
    refused = CliRunner().invoke(cli, ["submit", str(scan), "--server", url])
    assert refused.exit_code == 2 and "unauthorized" in refused.output
    accepted = CliRunner().invoke(
        cli, ["submit", str(scan), "--server", url, "--key", created.stdout.strip()]
    )
    assert accepted.exit_code == 0, accepted.output


def test_db_upgrade_migrates_and_db_current_reports_the_revision(tmp_path):
    from worker.db import head_revision

    url = f"sqlite:///{tmp_path / 'fresh.sqlite3'}"
    behind = CliRunner().invoke(cli, ["db", "current", "--db", url])
    assert behind.exit_code == 1 and f"current none, newest {head_revision()}" in behind.stdout
    upgraded = CliRunner().invoke(cli, ["db", "upgrade", "--db", url])
    assert upgraded.exit_code == 0 and f"at revision {head_revision()}" in upgraded.stdout
    current = CliRunner().invoke(cli, ["db", "current", "--db", url])
    assert current.exit_code == 0 and f"current {head_revision()}" in current.stdout
    dispose_all()


def test_submit_format_faces_lod_become_the_jobs_export_options(server, tmp_path):
    url, _ = server
    scan = write_scan(tmp_path / "part.ply", n=300)
    out = tmp_path / "m.stl"
    result = CliRunner().invoke(
        cli,
        ["submit", str(scan), "--server", url, "--format", "stl,glb", "--faces", "12", "--lod", "--wait"]
        + ["--out", str(out)],
    )
    assert result.exit_code == 0, result.output
    job = json.loads(result.stdout)
    assert job["status"] == "succeeded"
    assert job["options"]["outputs"] == ["stl", "glb", "metrics", "preview"]
    assert job["options"]["faces"] == 12 and job["options"]["lod"] is True
    names = {a["name"] for a in job["artifacts"]}
    assert {"mesh.stl", "mesh.glb", "mesh_lod1.stl", "mesh_lod1.glb", "metrics.json", "preview.png"} <= names
    assert len(trimesh.load(out, force="mesh").faces) == 12  # --wait fetched the first --format


def test_submit_unknown_format_exits_2_before_uploading(server, tmp_path):
    url, settings = server
    scan = write_scan(tmp_path / "part.ply", n=300)
    result = CliRunner().invoke(cli, ["submit", str(scan), "--server", url, "--format", "glb,step"])
    assert result.exit_code == 2 and "unknown formats ['step']" in result.output
    assert not list((settings.data_dir / "artifacts").glob("inputs/*"))


def test_submit_batch_passes_the_export_options_to_every_job(server, tmp_path):
    url, _ = server
    folder = tmp_path / "scans"
    folder.mkdir()
    for i in range(2):
        write_scan(folder / f"s{i}.ply", n=300, seed=i)
    result = CliRunner().invoke(
        cli, ["submit-batch", str(folder), "--server", url, "--format", "obj", "--faces", "10"]
    )
    assert result.exit_code == 0, result.output
    batch = json.loads(result.stdout)
    assert [j["options"]["outputs"] for j in batch["jobs"]] == [["obj", "metrics", "preview"]] * 2
    assert {j["options"]["faces"] for j in batch["jobs"]} == {10}


def test_submit_batch_wait_downloads_every_mesh_and_exits_0(server, tmp_path):
    url, _ = server
    folder = tmp_path / "scans"
    folder.mkdir()
    for i in range(2):
        write_scan(folder / f"s{i}.ply", n=300, seed=i)
    out = tmp_path / "meshes"
    result = CliRunner().invoke(
        cli, ["submit-batch", str(folder), "--server", url, "--format", "stl", "--wait", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    batch = json.loads(result.stdout)
    assert batch["counts"]["succeeded"] == 2
    assert sorted(p.name for p in out.iterdir()) == ["s0.stl", "s1.stl"]
    assert len(trimesh.load(out / "s0.stl", force="mesh").faces) == 12


def test_upload_progress_counts_every_byte_httpx_sends(tmp_path):
    import httpx

    from service.commands import _ReadProgress

    scan = write_scan(tmp_path / "part.ply", n=300)
    sent = []
    with open(scan, "rb") as fh:
        request = httpx.Request(
            "POST", "http://x/reconstruct", files={"file": ("part.ply", _ReadProgress(fh, sent.append))}
        )
        body = request.read()
    assert sum(sent) == scan.stat().st_size and scan.read_bytes() in body
    assert int(request.headers["content-length"]) == len(body)


def test_submit_large_scan_goes_by_resumable_upload_and_survives_a_dropped_part(
    server, tmp_path, monkeypatch
):
    import httpx

    url, _settings = server
    scan = write_scan(tmp_path / "part.ply", n=300)
    put, dropped = httpx.Client.put, []

    def drop_part_2_once(self, path, **kwargs):
        if path.endswith("/parts/2") and not dropped:
            dropped.append(path)
            raise httpx.RemoteProtocolError("connection dropped mid-part")
        return put(self, path, **kwargs)

    monkeypatch.setattr(httpx.Client, "put", drop_part_2_once)
    size = scan.stat().st_size
    result = CliRunner().invoke(
        cli,
        ["submit", str(scan), "--server", url, "--resumable-above", "1000", "--part-bytes", "1024", "--wait"]
        + ["--out", str(tmp_path / "m.glb")],
    )
    assert result.exit_code == 0, result.output
    assert dropped and "upload " in result.stderr
    job = json.loads(result.stdout)
    assert job["status"] == "succeeded" and job["input"]["bytes"] == size
    assert job["input"]["sha256"] == hashlib.sha256(scan.read_bytes()).hexdigest()
    assert len(trimesh.load(tmp_path / "m.glb", force="mesh").faces) == 12


def test_submit_resumes_an_earlier_upload_after_its_stored_parts(server, tmp_path):
    import httpx

    url, _ = server
    scan = write_scan(tmp_path / "part.ply", n=300)
    data = scan.read_bytes()
    with httpx.Client(base_url=url) as client:  # a client that died after part 1
        upload = client.post("/uploads", json={"filename": "part.ply", "size": len(data)}).json()
        assert client.put(f"/uploads/{upload['id']}/parts/1", content=data[:1024]).status_code == 200
    result = CliRunner().invoke(
        cli, ["submit", str(scan), "--server", url, "--upload-id", upload["id"], "--part-bytes", "1024"]
    )
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["input"]["bytes"] == len(data)


def test_submit_wait_without_out_writes_to_the_working_directory_not_beside_the_scan(
    server, tmp_path, monkeypatch
):
    url, _ = server
    store = tmp_path / "scans"
    store.mkdir()
    scan = write_scan(store / "part.ply", n=300)
    store.chmod(0o555)  # a read-only scan store
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    try:
        result = CliRunner().invoke(cli, ["submit", str(scan), "--server", url, "--wait"])
    finally:
        store.chmod(0o755)
    assert result.exit_code == 0, result.output
    assert (work / "part.glb").is_file() and not (store / "part.glb").exists()
