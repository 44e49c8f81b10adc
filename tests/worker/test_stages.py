"""worker.stages: checkpoint records are reused only when their fingerprint matches and their
objects are intact; the pipeline's result survives the .npz round trip without pickles.
"""

from __future__ import annotations

import tempfile

import numpy as np
import pytest

from models.export.frame import UpFrame
from worker import jobs, stages
from worker.artifacts import LocalArtifactStore, attempt_prefix


def test_verified_needs_the_fingerprint_and_intact_objects(tmp_path):
    store = LocalArtifactStore(tmp_path)
    entry = stages.save(store, "jobs/j/attempts/001-a/load/cloud.npz", b"saved bytes")
    record = stages.checkpoint("fp", {"cloud.npz": entry})
    assert stages.verified(store, record, "fp") == record
    assert stages.verified(store, record, "other options") is None
    assert stages.verified(store, None, "fp") is None
    store.put_bytes(entry["key"], b"saved bytez")  # same size, other bytes
    assert stages.verified(store, record, "fp") is None
    store.delete_prefix(entry["key"])
    assert stages.verified(store, record, "fp") is None


def test_a_checkpoint_file_never_unpickles(tmp_path):
    path = tmp_path / "evil.npz"
    np.savez(path, header=np.frombuffer(b"{}", dtype=np.uint8), points=np.array([object()], dtype=object))
    with pytest.raises(ValueError, match="pickle"):
        stages.decode_cloud(path)


def test_stage_outputs_round_trip_the_pipeline_result_with_objects_and_completed_cloud():
    from models.pipeline import ReconstructionResult
    from models.scene.cluster import SceneObject
    from models.scene.run import ObjectResult
    from models.structures import Mesh, PointCloud

    mesh = Mesh(
        vertices=np.random.default_rng(0).normal(size=(4, 3)),
        faces=np.array([[0, 1, 2], [0, 2, 3]]),
        vertex_attributes={"distance_to_scan": np.arange(4, dtype=np.float32)},
        units="mm",
    )
    record = SceneObject(0, "object_00", 4, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.5, 0.5, 0.5))
    result = ReconstructionResult(
        mesh=mesh,
        metrics={"mesh": {"watertight": False}, "nan": float("nan")},
        completed=PointCloud(points=np.ones((5, 3), dtype=np.float32), units="mm", meta={"k": 1}),
        timings={"total": 1.5},
        objects=(ObjectResult(record=record, mesh=mesh, metrics={"faces": 2}),),
        up=UpFrame((0.0, -1.0, 0.0), "camera"),
    )
    with tempfile.NamedTemporaryFile(suffix=".npz") as fh:
        fh.write(stages.encode_result(result))
        fh.flush()
        back = stages.decode_result(fh.name)
    assert np.array_equal(back.mesh.vertices, mesh.vertices) and back.mesh.vertices.dtype == np.float64
    assert np.array_equal(back.mesh.faces, mesh.faces) and back.mesh.units == "mm"
    assert np.array_equal(back.mesh.vertex_attributes["distance_to_scan"], np.arange(4))
    assert back.completed.meta == {"k": 1} and back.completed.points.shape == (5, 3)
    assert back.objects[0].record == record and back.objects[0].metrics == {"faces": 2}
    assert back.timings == {"total": 1.5} and np.isnan(back.metrics["nan"])
    assert back.up == result.up  # a resumed write stage stands the mesh on the same up


def test_the_load_checkpoint_keeps_a_gridded_scans_no_return_directions(tmp_path):
    from models.structures import PointCloud

    directions = np.array([[1.0, 0, 0], [0, 1.0, 0]], np.float32)
    cloud = PointCloud(
        points=np.ones((3, 3), np.float32),
        scanner_positions=np.zeros((1, 3), np.float32),
        scan_index=np.zeros(3, np.int32),
        no_return_directions=directions,
        no_return_scan_index=np.zeros(2, np.int32),
        meta={"no_return_model": "spherical"},
    )
    path = tmp_path / "cloud.npz"
    path.write_bytes(stages.encode_cloud(cloud))
    back = stages.decode_cloud(path)
    assert np.array_equal(back.no_return_directions, directions)
    assert np.array_equal(back.no_return_scan_index, [0, 0])


def test_attempts_in_use_are_the_checkpointed_ones_and_the_live_lease_holders():
    old, stale = attempt_prefix("j", 1, "first-owner"), attempt_prefix("j", 2, "second-owner")
    live = attempt_prefix("j", 3, "third-owner")
    records = {
        "load": stages.checkpoint(
            "fp", {"cloud.npz": {"key": f"{old}/load/cloud.npz", "size": 1, "sha256": "0"}}
        )
    }
    running = jobs.Job(
        id="j", status=jobs.RUNNING, attempts=3, lease_owner="third-owner", checkpoints=records
    )
    assert stages.attempts_in_use(running) == {old, live}  # the second attempt lost its lease: garbage
    requeued = jobs.Job(id="j", status=jobs.QUEUED, attempts=3, lease_owner=None, checkpoints=records)
    assert stages.attempts_in_use(requeued) == {old}
    ended = jobs.Job(id="j", status=jobs.FAILED, attempts=3, lease_owner=None, checkpoints={})
    assert stages.attempts_in_use(ended) == set() and stale not in stages.attempts_in_use(running)
