"""The two-stage ``c2r3d`` method: registration, option checks, weights errors, frame mapping."""

from __future__ import annotations

import numpy as np
import pytest

from models.completion.method import reconstruct_two_stage, reconstruct_two_stage_adaptive
from models.completion.outputs import completion_outputs
from models.errors import InvalidInput, WeightsUnavailable
from models.methods import MethodResult, TwoStageOptions
from models.structures import Mesh, PointCloud, Transform


def _cloud() -> PointCloud:
    p = np.random.default_rng(0).normal(size=(500, 3))
    return PointCloud(points=(p / np.linalg.norm(p, axis=1, keepdims=True)).astype(np.float32))


def test_c2r3d_is_registered_in_the_pipeline():
    from models.pipeline import get_method

    spec = get_method("c2r3d")
    assert spec.run.resolve() is reconstruct_two_stage and spec.learned


def test_reconstruct_two_stage_rejects_unknown_completion_mode():
    with pytest.raises(InvalidInput) as e:
        reconstruct_two_stage(_cloud(), TwoStageOptions(completion="maybe"))
    assert e.value.code == "invalid_option"


def test_reconstruct_two_stage_without_completion_weights_raises(tmp_path):
    with pytest.raises(WeightsUnavailable):
        reconstruct_two_stage(_cloud(), TwoStageOptions(completion="on"), checkpoint_dir=tmp_path)


def test_completion_outputs_maps_completed_cloud_to_scan_frame():
    unit = PointCloud(
        points=np.array([[0.5, 0, 0], [0, -1, 0]], np.float32),
        normals=np.array([[1, 0, 0], [0, -1, 0]], np.float32),
        meta={"observed": np.array([True, False])},
    )
    mesh = Mesh(
        vertices=np.zeros((3, 3)),
        faces=np.array([[0, 1, 2]]),
        vertex_attributes={
            "observed": np.array([1, 0, 1], np.uint8),
            "distance_to_scan": np.zeros(3, np.float32),
        },
    )
    result = MethodResult(
        mesh=mesh,
        completed=unit,
        report={"completion": {"mode": "on", "ran": True, "used": True, "coverage_estimate": 0.4}},
    )
    tf = Transform(center=np.array([10.0, 0, 0]), scale=0.1)
    scan = PointCloud(points=np.zeros((1, 3), np.float32), units="mm", offset=np.array([1000.0, 0, 0]))
    completed, metrics = completion_outputs(result, mesh, tf, scan)
    assert np.allclose(completed.points, [[15, 0, 0], [10, -10, 0]])
    assert completed.units == "mm" and completed.offset[0] == 1000.0
    assert completed.meta["observed"].tolist() == [True, False]
    assert metrics["completion"]["coverage_estimate"] == 0.4 and "provenance" in metrics


def test_completion_outputs_of_a_bare_mesh_result_is_empty():
    mesh = Mesh(vertices=np.zeros((3, 3)), faces=np.array([[0, 1, 2]]))
    assert completion_outputs(MethodResult(mesh), mesh, Transform.identity(), _cloud()) == (None, {})


def _weights_ready() -> bool:
    from models.checkpoints import DEFAULT_CHECKPOINT_DIR
    from models.nets.completion import COMPLETION_RECORD
    from models.nets.occupancy_method import weights_ready

    return weights_ready() and (DEFAULT_CHECKPOINT_DIR / COMPLETION_RECORD).is_file()


@pytest.mark.slow
@pytest.mark.skipif(not _weights_ready(), reason="occupancy or completion weights not shipped yet")
def test_pipeline_c2r3d_writes_completed_cloud_and_provenance():
    from models.data.generate import part_of
    from models.data.parts import make_part
    from models.data.scanner import scan_mesh
    from models.pipeline import ReconstructOptions
    from models.reconstruct import reconstruct

    family, seed = part_of("test", 1)
    mesh = make_part(family, seed)
    scan = scan_mesh(mesh, "single-view", seed=7)
    res = reconstruct(scan, ReconstructOptions(method="c2r3d", completion="on", resolution=64))
    assert res.completed is not None and res.completed.normals is not None
    assert res.completed.meta["observed"].any() and (~res.completed.meta["observed"]).any()
    attrs = res.mesh.vertex_attributes
    assert attrs["observed"].shape == (len(res.mesh.vertices),)
    assert 0.0 < res.metrics["provenance"]["observed_surface_share"] < 1.0
    assert res.metrics["completion"]["used"] is True


def test_c2r3d_adaptive_is_registered_with_adaptive_density():
    from models.completion.method import ADAPTIVE_OPTIONS, DEFAULT_OPTIONS
    from models.pipeline import get_method

    spec = get_method("c2r3d-adaptive")
    assert spec.run.resolve() is reconstruct_two_stage_adaptive and spec.learned
    assert ADAPTIVE_OPTIONS.density == "adaptive" and DEFAULT_OPTIONS.density == "fixed"
    assert ADAPTIVE_OPTIONS.max_output > DEFAULT_OPTIONS.n_output


def test_c2r3d_adaptive_without_completion_weights_raises(tmp_path):
    from models.completion.method import reconstruct_two_stage_adaptive

    with pytest.raises(WeightsUnavailable):
        reconstruct_two_stage_adaptive(_cloud(), TwoStageOptions(completion="on"), checkpoint_dir=tmp_path)
