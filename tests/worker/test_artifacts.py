from __future__ import annotations

import hashlib

import pytest

from models.errors import InvalidInput
from worker.artifacts import LocalArtifactStore, safe_name


def test_put_bytes_is_atomic_and_leaves_no_temp_files(tmp_path):
    store = LocalArtifactStore(tmp_path)
    size, sha = store.put_bytes("jobs/a/attempts/1/mesh.glb", b"abc")
    assert (size, sha) == (3, hashlib.sha256(b"abc").hexdigest())
    assert store.list("jobs/a") == ["jobs/a/attempts/1/mesh.glb"]
    assert [p.name for p in (tmp_path / "jobs/a/attempts/1").iterdir()] == ["mesh.glb"]


def test_put_stream_failure_leaves_nothing_behind(tmp_path):
    store = LocalArtifactStore(tmp_path)

    def chunks():
        yield b"part"
        raise OSError("disk full")

    with pytest.raises(OSError):
        store.put_stream("x/y.bin", chunks())
    assert not store.exists("x/y.bin") and list((tmp_path / "x").iterdir()) == []


@pytest.mark.parametrize("key", ["../escape", "/abs/path", "a/../../b", ""])
def test_keys_outside_the_root_are_refused(tmp_path, key):
    with pytest.raises(InvalidInput):
        LocalArtifactStore(tmp_path).local_path(key)


def test_put_file_move_and_delete_prefix(tmp_path):
    store = LocalArtifactStore(tmp_path / "root")
    src = tmp_path / "root" / "incoming.tmp"
    src.write_bytes(b"data")
    store.put_file("inputs/j/scan.ply", src, move=True)
    assert not src.exists() and store.open("inputs/j/scan.ply").read() == b"data"
    store.delete_prefix("inputs/j")
    assert not store.exists("inputs/j/scan.ply")


def test_safe_name_keeps_extension_and_strips_paths():
    assert safe_name("../../etc/passwd", "x") == "passwd"
    assert safe_name("C:\\scans\\hall 3.e57", "x") == "hall_3.e57"
    assert safe_name("", "scan") == "scan"


def test_both_backends_implement_the_artifact_store_protocol_with_its_signatures(tmp_path):
    import inspect

    from worker.artifacts import ArtifactStore
    from worker.artifacts_s3 import S3ArtifactStore

    members = [
        name
        for name, value in vars(ArtifactStore).items()
        if inspect.isfunction(value) and not name.startswith("_")
    ]
    assert {"put_file", "stat", "iter_range", "publish", "read_manifest", "delete_prefix"} <= set(members)
    for backend in (LocalArtifactStore, S3ArtifactStore):
        for name in members:
            wanted = inspect.signature(getattr(ArtifactStore, name))
            got = inspect.signature(getattr(backend, name))
            assert list(got.parameters) == list(wanted.parameters), (backend.__name__, name)
            assert [p.default for p in got.parameters.values()] == [
                p.default for p in wanted.parameters.values()
            ], (backend.__name__, name)
    assert isinstance(LocalArtifactStore(tmp_path), ArtifactStore)
    assert isinstance(S3ArtifactStore("b", cache_dir=tmp_path, client=object()), ArtifactStore)
