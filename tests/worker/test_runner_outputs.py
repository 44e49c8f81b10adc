"""run_job's digital-twin outputs: the job's ``outputs``/``faces``/``lod``/``smooth``/
``center`` go through ``models.export.export``; every artifact is stored with its media type and
the export report lands in metrics.json. The runner is called directly with a stand-in
reconstruction that returns a small watertight sphere (mm, off the origin).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from models.export import media_type
from models.export.frame import UpFrame
from models.pipeline import ReconstructionResult
from models.structures import Mesh
from tests.worker.helpers import write_scan
from worker import jobs
from worker.db import session_scope
from worker.outputs import artifact_media_type, export_options_for
from worker.runner import run_job

# every GLB/USD written under tmp_path passes the format validators (tests/conformance.py)
pytestmark = pytest.mark.usefixtures("conforming_outputs")

#: the stand-in's sphere: radius 50 mm around this centre (mm), 5120 faces
CENTRE_MM = np.array([200.0, -30.0, 15.0])
RADIUS_MM = 50.0


def sphere_reconstruct(cloud, options, progress):
    """Stand-in for ``models.pipeline.reconstruct``: a watertight icosphere in the cloud's units."""
    for stage in ("normals", "reconstruct", "metrics"):
        progress(stage, 0.0)
        progress(stage, 1.0)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=RADIUS_MM)
    sphere.apply_translation(CENTRE_MM)
    return ReconstructionResult(
        mesh=Mesh.from_trimesh(sphere, units=cloud.units),
        metrics={"points": len(cloud), "units": cloud.units},
        completed=None,
        timings={"reconstruct": 0.01, "total": 0.02},
    )


@pytest.fixture
def make_job(settings, store, tmp_path):
    scan = write_scan(tmp_path / "scan.ply", n=300)  # sphere_cloud: units mm
    store.put_file("inputs/j/scan.ply", scan)

    def make(options: dict) -> str:
        with session_scope(settings.resolved_database_url) as s:
            return jobs.create_job(
                s,
                tenant="acme",
                method="poisson",
                input_key="inputs/j/scan.ply",
                input_format="ply",
                input_name="scan.ply",
                options=options,
                meta={"asset_id": "PUMP-0042"},
                max_attempts=2,
            ).id

    return make


def finished(settings, store, job_id):
    status = run_job(job_id, settings=settings, store=store, reconstruct=sphere_reconstruct)
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.get_job(s, None, job_id)
    assert status == jobs.SUCCEEDED, (job.error_code, job.error_message)
    return job


def local(store, job, name):
    return store.local_path(job.artifacts[name]["key"])


def test_run_job_writes_every_requested_format_and_lod_with_media_types(settings, store, make_job):
    job = finished(
        settings,
        store,
        make_job({"outputs": ["glb", "stl", "usdz", "obj", "metrics"], "faces": 2000, "lod": True}),
    )
    meshes = {
        f"mesh{suffix}.{ext}" for suffix in ("", "_lod1", "_lod2") for ext in ("glb", "stl", "usdz", "obj")
    }
    assert set(job.artifacts) == meshes | {"metrics.json"}
    for name, artifact in job.artifacts.items():
        if name != "metrics.json":
            assert artifact["media_type"] == media_type(name)
        assert artifact["size"] == local(store, job, name).stat().st_size > 0
    assert job.artifacts["mesh.usdz"]["media_type"] == "model/vnd.usdz+zip"
    faces = []
    for name in ("mesh.glb", "mesh_lod1.glb", "mesh_lod2.glb"):
        mesh = trimesh.load(local(store, job, name), file_type="glb", force="mesh")
        assert mesh.is_watertight, name
        faces.append(len(mesh.faces))
    assert faces[0] <= 2000 and faces[0] > faces[1] > faces[2]
    stl = trimesh.load(local(store, job, "mesh_lod1.stl"), file_type="stl")
    assert len(stl.faces) == faces[1] and stl.is_watertight


def test_run_job_glb_and_usd_in_metres_stl_in_scan_units_with_job_metadata(settings, store, make_job):
    from pxr import Usd, UsdGeom

    job = finished(settings, store, make_job({"outputs": ["glb", "stl", "usdz"]}))
    glb = trimesh.load(local(store, job, "mesh.glb"), file_type="glb")
    assert glb.metadata["units"] == "m" and glb.metadata["original_units"] == "mm"
    assert glb.metadata["job_id"] == job.id and glb.metadata["job_metadata"] == {"asset_id": "PUMP-0042"}
    assert glb.metadata["source"] == "scan.ply" and glb.metadata["metrics"]["points"] == 300
    glb_mesh = trimesh.load(local(store, job, "mesh.glb"), file_type="glb", force="mesh")
    scan_frame = UpFrame.from_dict(glb.metadata["up"]).points_to_scan_frame(glb_mesh.vertices)
    centre = (scan_frame.min(axis=0) + scan_frame.max(axis=0)) / 2
    assert np.allclose(centre, CENTRE_MM * 1e-3, atol=1e-6)  # metres, scan frame under the up root
    stl = trimesh.load(local(store, job, "mesh.stl"), file_type="stl")
    assert np.allclose(stl.bounds.mean(axis=0), CENTRE_MM, atol=1e-3)  # the scan's millimetres
    stage = Usd.Stage.Open(str(local(store, job, "mesh.usdz")))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert json.loads(stage.GetDefaultPrim().GetCustomData()["c2r3d_json"])["job_id"] == job.id


def test_run_job_default_outputs_are_glb_and_ply_without_lod(settings, store, make_job):
    job = finished(settings, store, make_job({}))  # a row that predates the export options
    assert set(job.artifacts) == {"mesh.glb", "mesh.ply", "metrics.json", "preview.png"}
    assert job.artifacts["mesh.ply"]["media_type"] == "application/x-ply"
    assert job.artifacts["preview.png"]["media_type"] == "image/png"
    mesh = trimesh.load(local(store, job, "mesh.glb"), file_type="glb", force="mesh")
    assert len(mesh.faces) == 5120  # no face budget: full resolution
    assert "export" in job.timings


def test_run_job_metrics_json_carries_the_export_report(settings, store, make_job):
    job = finished(
        settings, store, make_job({"outputs": ["glb", "metrics"], "faces": 3000, "lod": True, "smooth": 2})
    )
    document = json.loads(local(store, job, "metrics.json").read_text())
    report = document["export"]
    assert set(report["bytes"]) == {"mesh.glb", "mesh_lod1.glb", "mesh_lod2.glb"}
    assert report["bytes"]["mesh_lod1.glb"] == job.artifacts["mesh_lod1.glb"]["size"]
    assert report["units"] == {"original": "mm", "scale_to_metres": 1e-3} and report["frame"] == "scan"
    assert len(report["levels"]) == 3 and report["watertight"] is True
    assert document["options"]["faces"] == 3000 and document["artifacts"] == sorted(job.artifacts)
    glb = trimesh.load(local(store, job, "mesh.glb"), file_type="glb")
    assert glb.metadata["postprocess"]["smooth_iterations"] == 2


def test_run_job_center_moves_the_bounding_box_centre_to_the_origin(settings, store, make_job):
    job = finished(settings, store, make_job({"outputs": ["ply", "metrics"], "center": True}))
    mesh = trimesh.load(local(store, job, "mesh.ply"), file_type="ply")
    assert np.allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-3)
    report = json.loads(local(store, job, "metrics.json").read_text())["export"]
    assert report["frame"] == "centered" and np.allclose(report["center_offset"], CENTRE_MM, atol=1e-3)


def test_run_job_without_mesh_formats_writes_no_mesh(settings, store, make_job):
    job = finished(settings, store, make_job({"outputs": ["metrics"], "lod": True}))
    assert set(job.artifacts) == {"metrics.json"}
    assert json.loads(local(store, job, "metrics.json").read_text())["export"] is None


def test_export_options_for_takes_mesh_formats_in_order_and_defaults():
    options = export_options_for(
        {
            "outputs": ["metrics", "usdz", "glb", "preview"],
            "faces": 50,
            "lod": True,
            "smooth": 3,
            "center": True,
        }
    )
    assert (options.formats, options.faces, options.lod, options.smooth, options.center) == (
        ("usdz", "glb"),
        50,
        True,
        3,
        True,
    )
    old = export_options_for({"outputs": ["glb", "ply"]})
    assert (old.formats, old.faces, old.lod, old.smooth, old.center) == (
        ("glb", "ply"),
        None,
        False,
        0,
        False,
    )
    assert export_options_for({}).formats == ("glb", "ply")


def test_artifact_media_type_of_mesh_and_other_artifacts():
    assert artifact_media_type("mesh_lod2.usdz") == "model/vnd.usdz+zip"
    assert artifact_media_type("mesh.stl") == "model/stl"
    assert artifact_media_type("completed.ply") == "application/x-ply"
    assert artifact_media_type("metrics.json") == "application/json"
    assert artifact_media_type("preview.png") == "image/png"
