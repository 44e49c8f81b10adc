"""Digital-twin outputs end to end against real processes: a uvicorn API and a
``python -m worker`` Celery worker on the machine's Redis and a fresh PostgreSQL database.
Submit a real sample with ``outputs=glb,stl,usdz&lod=true``, poll to ``succeeded``, download
``mesh_lod1.glb`` and ``mesh.usdz`` and read them back with trimesh and pxr.
"""

from __future__ import annotations

import io

import pytest
import trimesh

from tests.worker.stack import scale_out_stack
from tests.worker.test_main import SAMPLE, sample_scan

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(300)]


def test_submit_with_lod_and_usdz_downloads_loadable_levels(tmp_path):
    from pxr import Usd, UsdGeom

    with scale_out_stack(tmp_path, lease_seconds=10, reaper_interval_seconds=2) as stack:
        with stack.client() as c, open(sample_scan(tmp_path), "rb") as fh:
            r = c.post(
                "/reconstruct",
                files={"file": (SAMPLE.name, fh)},
                data={"method": "ball-pivoting", "outputs": "glb,stl,usdz,metrics", "lod": "true"},
            )
            assert r.status_code == 202, r.text
            assert r.json()["options"]["outputs"] == ["glb", "stl", "usdz", "metrics"]
            job = stack.wait(r.json()["id"], timeout=180, client=c)
            assert job["status"] == "succeeded", (job, stack.log_tail())
            types = {a["name"]: a["media_type"] for a in job["artifacts"]}
            assert (
                types["mesh_lod1.glb"] == "model/gltf-binary" and types["mesh.usdz"] == "model/vnd.usdz+zip"
            )
            assert {"mesh_lod2.glb", "mesh.stl", "mesh_lod1.stl", "mesh_lod1.usdz"} <= set(types)
            assert "mesh.ply" not in types
            full = trimesh.load(
                io.BytesIO(c.get(job["links"]["mesh.glb"]).content), file_type="glb", force="mesh"
            )
            lod1 = c.get(job["links"]["mesh_lod1.glb"])
            assert lod1.status_code == 200 and lod1.headers["content-type"] == "model/gltf-binary"
            coarse = trimesh.load(io.BytesIO(lod1.content), file_type="glb", force="mesh")
            assert 0 < len(coarse.faces) < len(full.faces)
            usdz = c.get(job["links"]["mesh.usdz"])
            assert usdz.status_code == 200 and usdz.headers["content-type"] == "model/vnd.usdz+zip"
            metrics = c.get(job["links"]["metrics.json"]).json()
        path = tmp_path / "downloaded.usdz"
        path.write_bytes(usdz.content)
        stage = Usd.Stage.Open(str(path))
        assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/mesh"))
        assert len(mesh.GetFaceVertexCountsAttr().Get()) == len(full.faces)
        assert metrics["export"]["bytes"]["mesh_lod1.glb"] == len(lod1.content)
