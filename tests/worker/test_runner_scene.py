"""run_job with scene options (passed through): the stored options reach
``models.pipeline.reconstruct`` as the CLI maps them (``models.scene.options.scene_options_from``),
and with ``mode=all`` every object's mesh and ``scene.glb`` are stored as artifacts. The real
pipeline runs (``implicit-hoppe`` at resolution 32) on a synthetic cloud of two separate
spheres, in metres.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from models.io import write_cloud
from models.pipeline import ReconstructOptions
from models.reconstruct import reconstruct as pipeline_reconstruct
from models.scene.config import SceneConfig
from models.scene.options import scene_options_from
from models.scene.region import Ball, Box
from models.structures import PointCloud
from worker import jobs
from worker.db import session_scope
from worker.runner import _options_for, run_job

# every GLB/USD written under tmp_path passes the format validators (tests/conformance.py)
pytestmark = pytest.mark.usefixtures("conforming_outputs")

#: the two spheres: centres (m) and radii (m); 0.4 m apart, far beyond any clustering gap
CENTRES = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0]])
RADII = (0.12, 0.08)


def two_spheres(n: int = 2500, seed: int = 0) -> PointCloud:
    """points: (2n, 3) float32, n on each sphere surface, metres"""
    rng = np.random.default_rng(seed)
    parts = []
    for centre, radius in zip(CENTRES, RADII, strict=True):
        p = rng.normal(size=(n, 3))
        parts.append(centre + radius * p / np.linalg.norm(p, axis=1, keepdims=True))
    return PointCloud(points=np.concatenate(parts).astype(np.float32), units="m")


@pytest.fixture
def make_job(settings, store, tmp_path):
    scan = tmp_path / "cell.ply"
    write_cloud(two_spheres(), scan, format="ply")
    store.put_file("inputs/j/cell.ply", scan)

    def make(options: dict, method: str = "implicit-hoppe") -> jobs.Job:
        with session_scope(settings.resolved_database_url) as s:
            return jobs.create_job(
                s,
                tenant="acme",
                method=method,
                input_key="inputs/j/cell.ply",
                input_format="ply",
                input_name="cell.ply",
                options=options,
                meta={},
                max_attempts=2,
            )

    return make


SCENE = {
    "crop_box": [0.3, 0.0, 0.0, 0.6, 0.3, 0.3, 15.0],
    "roi": [0.3, 0.0, 0.0, 2.0],
    "mode": "all",
    "remove_floor": False,
    "up": [0.0, 0.0, 1.0],
    "max_range": 5.0,
    "gap": 0.05,
    "min_object_points": 100,
    "min_object_size": 0.01,
    "tiling": "off",
    "detail": 0.01,
    "tile_cells": 32,
}


def test_options_for_maps_scene_options_as_the_cli_does(settings, make_job):
    job = make_job({"resolution": 32, **SCENE})
    options = _options_for(job, None, settings)
    expected = scene_options_from(SCENE)
    assert isinstance(options.crop, Box) and isinstance(options.roi, Ball)
    assert (options.crop, options.roi, options.scene, options.tiling) == (
        expected["crop"],
        expected["roi"],
        expected["scene"],
        expected["tiling"],
    )
    assert options.scene.mode == "all" and options.scene.cluster.gap == 0.05
    assert options.scene.clean.up == (0.0, 0.0, 1.0) and options.tiling.tile_cells == 32


def test_options_for_a_row_without_scene_options_gets_the_defaults(settings, make_job):
    options = _options_for(make_job({"resolution": 32}), None, settings)
    defaults = ReconstructOptions()
    assert (options.crop, options.roi) == (None, None)
    assert options.scene == SceneConfig() == defaults.scene and options.tiling == defaults.tiling


def test_run_job_mode_all_stores_each_object_and_the_scene_glb(settings, store, make_job):
    job = make_job({"resolution": 32, "mode": "all", "outputs": ["glb", "ply", "metrics"]})
    status = run_job(job.id, settings=settings, store=store, reconstruct=pipeline_reconstruct)
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.get_job(s, None, job.id)
    assert status == jobs.SUCCEEDED, (job.error_code, job.error_message)
    names = set(job.artifacts)
    assert {"objects/00/mesh.glb", "objects/00/mesh.ply", "objects/01/mesh.glb", "scene.glb"} <= names
    assert not any(n.startswith("objects/02") for n in names)
    assert job.artifacts["scene.glb"]["media_type"] == "model/gltf-binary"
    assert job.artifacts["objects/01/mesh.ply"]["media_type"] == "application/x-ply"
    # object 00 is the larger sphere, in the scan's frame and metres
    big = trimesh.load(store.local_path(job.artifacts["objects/00/mesh.ply"]["key"]), force="mesh")
    small = trimesh.load(store.local_path(job.artifacts["objects/01/mesh.ply"]["key"]), force="mesh")
    assert np.allclose(big.bounds.mean(axis=0), CENTRES[0], atol=0.02)
    assert np.allclose(small.bounds.mean(axis=0), CENTRES[1], atol=0.02)
    assert big.is_watertight and small.is_watertight
    scene = trimesh.load(store.local_path(job.artifacts["scene.glb"]["key"]))
    assert sorted(scene.graph.nodes_geometry) == ["object_00", "object_01"]
    # mesh.glb stays the union of all objects; metrics.json lists every artifact
    union = trimesh.load(store.local_path(job.artifacts["mesh.ply"]["key"]), force="mesh")
    assert len(union.split(only_watertight=False)) == 2
    document = json.loads(store.local_path(job.artifacts["metrics.json"]["key"]).read_text())
    assert "scene.glb" in document["artifacts"] and "objects" in document["export"]["scene"]
