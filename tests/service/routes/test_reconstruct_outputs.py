"""Issue-10 options over HTTP (ASGI app, recording sender, runner run in-process): form fields
``outputs``/``faces``/``lod``/``smooth``/``center`` validated in the one error shape, stored on the
job, the same for batches, and the exported artifacts downloadable with their media types.
Also: bad ``Range`` headers answer in the one error shape.
"""

from __future__ import annotations

import io
import json

import pytest
import trimesh

from tests.service.conftest import assert_error
from tests.worker.helpers import write_scan
from tests.worker.test_runner_outputs import sphere_reconstruct

pytestmark = pytest.mark.anyio


@pytest.fixture
def scan_bytes(tmp_path):
    return write_scan(tmp_path / "scan.ply", n=400).read_bytes()


async def submit(client, scan_bytes, **fields):
    return await client.post("/reconstruct", files={"file": ("part.ply", scan_bytes)}, data=fields)


async def test_reconstruct_stores_export_options_on_the_job(client, sender, scan_bytes):
    r = await submit(
        client,
        scan_bytes,
        outputs="glb,stl,usdz,metrics",
        faces="3000",
        lod="true",
        smooth="2",
        center="false",
    )
    assert r.status_code == 202, r.text
    options = r.json()["options"]
    assert options["outputs"] == ["glb", "stl", "usdz", "metrics"]
    assert (options["faces"], options["lod"], options["smooth"], options["center"]) == (3000, True, 2, False)
    stored = (await client.get(f"/jobs/{r.json()['id']}")).json()["options"]
    assert stored == options


async def test_reconstruct_repeated_outputs_fields_and_blank_faces(client, scan_bytes):
    r = await client.post(
        "/reconstruct",
        files={"file": ("part.ply", scan_bytes)},
        data={"outputs": ["glb", "obj"], "faces": ""},
    )
    assert r.status_code == 202, r.text
    assert r.json()["options"]["outputs"] == ["glb", "obj"] and r.json()["options"]["faces"] is None


@pytest.mark.parametrize(
    ("fields", "loc"),
    [
        ({"outputs": "glb,fbx"}, "outputs"),
        ({"faces": "3"}, "faces"),
        ({"faces": "lots"}, "faces"),
        ({"smooth": "-2"}, "smooth"),
        ({"lod": "sometimes"}, "lod"),
        ({"center": "middle"}, "center"),
    ],
)
async def test_reconstruct_bad_export_option_is_422_naming_the_field(client, sender, scan_bytes, fields, loc):
    err = assert_error(await submit(client, scan_bytes, **fields), 422, "validation_error")
    assert [e["loc"][-1] for e in err["details"]["errors"]] == [loc]
    assert sender.sent == []


async def test_batches_multipart_and_manifest_take_the_same_export_options(client, tmp_path):
    files = [
        ("files", (f"s{i}.ply", write_scan(tmp_path / f"s{i}.ply", n=300, seed=i).read_bytes()))
        for i in range(2)
    ]
    r = await client.post("/batches", files=files, data={"outputs": "glb,usdz", "lod": "true"})
    assert r.status_code == 202, r.text
    for job in r.json()["jobs"]:
        assert job["options"]["outputs"] == ["glb", "usdz"] and job["options"]["lod"] is True
    bad = await client.post("/batches", files=files, data={"faces": "0"})
    assert_error(bad, 422, "validation_error")
    data = write_scan(tmp_path / "u.ply", n=300).read_bytes()
    upload = (await client.post("/uploads", json={"filename": "u.ply", "size": len(data)})).json()
    await client.put(f"/uploads/{upload['id']}/parts/1", content=data)
    await client.post(f"/uploads/{upload['id']}/commit")
    manifest = {"items": [{"upload_id": upload["id"], "outputs": ["stl"], "faces": 500, "center": True}]}
    r = await client.post("/batches", json=manifest)
    assert r.status_code == 202, r.text
    options = r.json()["jobs"][0]["options"]
    assert (options["outputs"], options["faces"], options["center"]) == (["stl"], 500, True)
    bad = await client.post("/batches", json={"items": [{"upload_id": upload["id"], "smooth": -1}]})
    assert_error(bad, 422, "validation_error")


async def test_reconstruct_lod_and_usdz_artifacts_download_with_media_types(client, sender, scan_bytes):
    from pxr import Usd, UsdGeom

    job = (await submit(client, scan_bytes, outputs="glb,stl,usdz,metrics", lod="true")).json()
    sender.run(job["id"], reconstruct=sphere_reconstruct)
    listed = (await client.get(f"/jobs/{job['id']}")).json()
    assert listed["status"] == "succeeded", listed["error"]
    names = {a["name"]: a["media_type"] for a in listed["artifacts"]}
    assert {"mesh.glb", "mesh_lod1.glb", "mesh_lod2.glb", "mesh.stl", "mesh_lod1.stl", "mesh.usdz"} <= set(
        names
    )
    assert "mesh.ply" not in names and "preview.png" not in names
    lod1 = await client.get(listed["links"]["mesh_lod1.glb"])
    assert lod1.status_code == 200 and lod1.headers["content-type"] == "model/gltf-binary"
    full = trimesh.load(
        io.BytesIO((await client.get(listed["links"]["mesh.glb"])).content), file_type="glb", force="mesh"
    )
    coarse = trimesh.load(io.BytesIO(lod1.content), file_type="glb", force="mesh")
    assert coarse.is_watertight and len(coarse.faces) < len(full.faces)
    usdz = await client.get(listed["links"]["mesh.usdz"])
    assert usdz.headers["content-type"] == "model/vnd.usdz+zip"
    stl = await client.get(listed["links"]["mesh.stl"])
    assert stl.headers["content-type"] == "model/stl"
    path = sender.settings.data_dir / "downloaded.usdz"
    path.write_bytes(usdz.content)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    metrics = json.loads((await client.get(listed["links"]["metrics.json"])).content)
    assert set(metrics["export"]["bytes"]) == {n for n in names if n.startswith("mesh")}


@pytest.fixture
async def metrics_url(client, sender, scan_bytes):
    job = (await submit(client, scan_bytes, outputs="metrics")).json()
    sender.run(job["id"], reconstruct=sphere_reconstruct)
    return f"/jobs/{job['id']}/artifacts/metrics.json"


async def test_artifact_range_beyond_the_end_is_416_in_the_error_shape(client, metrics_url):
    size = len((await client.get(metrics_url)).content)
    r = await client.get(metrics_url, headers={"Range": f"bytes={size + 10}-"})
    err = assert_error(r, 416, "range_not_satisfiable")
    assert err["details"]["size"] == size and r.headers["content-range"] == f"bytes */{size}"


@pytest.mark.parametrize("header", ["bytes", "items=0-5", "bytes=9-3", "bytes=abc"])
async def test_artifact_malformed_range_is_400_in_the_error_shape(client, metrics_url, header):
    assert_error(await client.get(metrics_url, headers={"Range": header}), 400, "malformed_range")


async def test_artifact_range_ignored_when_if_range_does_not_match(client, metrics_url):
    full = (await client.get(metrics_url)).content
    r = await client.get(metrics_url, headers={"Range": "bytes=abc", "If-Range": '"another-etag"'})
    assert r.status_code == 200 and r.content == full
    ok = await client.get(metrics_url, headers={"Range": "bytes=0-9"})
    assert ok.status_code == 206 and ok.content == full[:10]
