from __future__ import annotations

import io

import pytest
import trimesh

from tests.service.conftest import assert_error
from tests.worker.helpers import write_scan

pytestmark = pytest.mark.anyio


@pytest.fixture
async def done_job(client, sender, tmp_path):
    data = write_scan(tmp_path / "scan.ply", n=300).read_bytes()
    job = (await client.post("/reconstruct", files={"file": ("a.ply", data)})).json()
    return job, sender


async def test_artifact_before_success_is_409(client, done_job):
    job, _ = done_job
    assert_error(await client.get(f"/jobs/{job['id']}/artifacts/mesh.glb"), 409, "job_not_ready")


async def test_artifact_glb_loads_with_etag_and_304(client, done_job):
    job, sender = done_job
    sender.run(job["id"])
    r = await client.get(f"/jobs/{job['id']}/artifacts/mesh.glb")
    assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
    mesh = trimesh.load(io.BytesIO(r.content), file_type="glb", force="mesh")
    assert len(mesh.faces) == 12
    etag = r.headers["etag"]
    listed = (await client.get(f"/jobs/{job['id']}")).json()
    assert etag == f'"{next(a for a in listed["artifacts"] if a["name"] == "mesh.glb")["sha256"]}"'
    again = await client.get(f"/jobs/{job['id']}/artifacts/mesh.glb", headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.content == b""


async def test_if_none_match_star_and_weak_tags_answer_304(client, done_job):
    job, sender = done_job
    sender.run(job["id"])
    url = f"/jobs/{job['id']}/artifacts/mesh.glb"
    etag = (await client.get(url)).headers["etag"]
    for header in ("*", f"W/{etag}", f'"other", {etag}', f'"other", W/{etag}'):
        r = await client.get(url, headers={"If-None-Match": header})
        assert r.status_code == 304 and r.headers["etag"] == etag, header
    assert (await client.get(url, headers={"If-None-Match": '"other"'})).status_code == 200


async def test_head_on_an_artifact_gives_its_headers_without_a_body(client, done_job):
    job, sender = done_job
    sender.run(job["id"])
    url = f"/jobs/{job['id']}/artifacts/mesh.glb"
    full = await client.get(url)
    head = await client.head(url)
    assert head.status_code == 200 and head.content == b""
    assert head.headers["etag"] == full.headers["etag"]
    assert int(head.headers["content-length"]) == len(full.content)
    assert head.headers["content-type"] == "model/gltf-binary"
    assert (await client.head(f"/jobs/{job['id']}/artifacts/nope.glb")).status_code == 404


async def test_artifact_range_request_returns_206_slice(client, done_job):
    job, sender = done_job
    sender.run(job["id"])
    full = (await client.get(f"/jobs/{job['id']}/artifacts/metrics.json")).content
    part = await client.get(f"/jobs/{job['id']}/artifacts/metrics.json", headers={"Range": "bytes=5-14"})
    assert part.status_code == 206 and part.content == full[5:15]
    assert part.headers["content-range"] == f"bytes 5-14/{len(full)}"


async def test_artifact_unknown_name_is_404_listing_available(client, done_job):
    job, sender = done_job
    sender.run(job["id"])
    err = assert_error(
        await client.get(f"/jobs/{job['id']}/artifacts/thumbnail.jpg"), 404, "artifact_not_found"
    )
    assert "mesh.glb" in err["details"]["available"]
