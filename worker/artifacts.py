"""The artifact store: inputs, per-attempt outputs and resumable-upload parts, addressed by keys.

Keys are relative POSIX paths (``inputs/<job>/scan.ply``, ``jobs/<job>/attempts/<n>-<owner>/mesh.glb``).
Every write goes to a temporary name in the same directory, is fsynced and then renamed, so a
reader never sees half a file. Each attempt of a job writes under its own prefix
(``attempt_prefix``); the runner then ``publish``es the finished attempt to
``jobs/<job>/published/<attempt>/`` (every file copied, ``_manifest.json`` written last) and the
job row's lease-guarded UPDATE (``worker.jobs.finish_job``) records the published keys, one
atomic step, so two deliveries of the same job never mix their outputs.

``ArtifactStore`` is the interface; ``LocalArtifactStore`` (a directory, the default) and
``worker.artifacts_s3.S3ArtifactStore`` (an S3-compatible bucket, for workers on several machines)
implement it; ``get_store`` picks one from the settings (``C2R3D_ARTIFACT_URL``).
``read_manifest`` gives the published set to readers that do not go through the job row (a
bucket consumer lists ``jobs/<job>/published/*/_manifest.json``).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path, PurePosixPath
from typing import BinaryIO, Protocol, runtime_checkable

from models.errors import InvalidInput

CHUNK = 1024 * 1024
#: name of the object ``publish`` writes last under the final prefix
MANIFEST = "_manifest.json"


def check_key(key: str) -> PurePosixPath:
    """A key as a relative POSIX path; ``InvalidInput`` ``invalid_key`` for an absolute, empty or
    ``..`` key (the store's half of the path-traversal guard, for every backend).
    """
    rel = PurePosixPath(key)
    if rel.is_absolute() or ".." in rel.parts or not rel.parts:
        raise InvalidInput(f"invalid artifact key {key!r}", code="invalid_key")
    return rel


@runtime_checkable
class ArtifactStore(Protocol):
    """What the API and the workers need of a store; ``LocalArtifactStore`` and
    ``worker.artifacts_s3.S3ArtifactStore`` satisfy it (checked by tests/worker/test_artifacts.py).
    """

    def put_file(self, key: str, source: Path, *, move: bool = False) -> tuple[int, str]:
        """Store ``source`` under ``key`` atomically; returns (size, sha256)."""

    def put_bytes(self, key: str, data: bytes) -> tuple[int, str]:
        """Store ``data`` under ``key`` atomically; returns (size, sha256)."""

    def put_stream(self, key: str, chunks: Iterable[bytes]) -> tuple[int, str]:
        """Store the concatenated ``chunks`` under ``key`` atomically; returns (size, sha256)."""

    def local_path(self, key: str) -> Path:
        """A local file holding the object (the file itself for the local backend)."""

    def exists(self, key: str) -> bool:
        """Whether an object is stored under ``key``."""

    def open(self, key: str) -> BinaryIO:
        """The object under ``key``, opened for binary reading; ``FileNotFoundError`` if absent."""

    def stat(self, key: str) -> tuple[int, str]:
        """(size, sha256) of the object; ``FileNotFoundError`` if absent."""

    def iter_range(
        self, key: str, start: int = 0, end: int | None = None, chunk: int = CHUNK
    ) -> Iterator[bytes]:
        """The bytes ``[start, end)`` of the object, streamed."""

    def delete_prefix(self, prefix: str) -> None:
        """Remove ``prefix`` and every object under it; nothing when there is none."""

    def list(self, prefix: str) -> list[str]:
        """The keys of the objects under ``prefix``, sorted; names starting with a dot (temporary files,
        cache tags) are left out.
        """

    def publish(self, source_prefix: str, dest_prefix: str) -> dict:
        """Copy ``source_prefix``'s objects to ``dest_prefix``, manifest last; returns the manifest."""

    def read_manifest(self, prefix: str) -> dict | None:
        """The manifest of the set published under ``prefix``, or None while nothing is published."""

    def check(self) -> None:
        """Raise if the store cannot be written (readiness)."""


def publish_set(
    store: ArtifactStore, source_prefix: str, dest_prefix: str, copy: Callable[[str, str], tuple[int, str]]
) -> dict:
    """The publish protocol every store follows: copy each object under ``source_prefix`` to
    ``dest_prefix`` with ``copy(source_key, dest_key) -> (size, sha256)``, then write the manifest
    ``{name: {key, size, sha256}}`` LAST, so a reader that sees the manifest sees every file.
    An already published set is returned unchanged and nothing is copied (first publisher wins).
    """
    existing = store.read_manifest(dest_prefix)
    if existing is not None:
        return existing
    manifest = {}
    for key in store.list(source_prefix):
        name = key[len(source_prefix) + 1 :]
        dest = f"{dest_prefix}/{name}"
        size, sha = copy(key, dest)
        manifest[name] = {"key": dest, "size": size, "sha256": sha}
    store.put_bytes(f"{dest_prefix}/{MANIFEST}", json.dumps(manifest, sort_keys=True).encode())
    return manifest


class LocalArtifactStore:
    """A directory on a local or shared filesystem."""

    def __init__(self, root: Path):
        self.root = Path(root).resolve()
        self.root.mkdir(parents=True, exist_ok=True)

    def _path(self, key: str) -> Path:
        return self.root.joinpath(*check_key(key).parts)

    def _tmp_for(self, path: Path) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        return path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")

    def _commit(self, tmp: Path, path: Path) -> None:
        os.replace(tmp, path)
        fd = os.open(path.parent, os.O_RDONLY)
        try:  # the rename itself must survive a crash: fsync the directory
            os.fsync(fd)
        finally:
            os.close(fd)

    def put_stream(self, key: str, chunks: Iterable[bytes]) -> tuple[int, str]:
        """Write ``chunks`` to a temporary file beside ``key``'s path, fsync it and rename it into place;
        returns (size, sha256). The temporary file is removed when writing fails.
        """
        path = self._path(key)
        tmp = self._tmp_for(path)
        digest, size = hashlib.sha256(), 0
        try:
            with open(tmp, "wb") as fh:
                for chunk in chunks:
                    fh.write(chunk)
                    digest.update(chunk)
                    size += len(chunk)
                fh.flush()
                os.fsync(fh.fileno())
            self._commit(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return size, digest.hexdigest()

    def put_bytes(self, key: str, data: bytes) -> tuple[int, str]:
        """Store ``data`` under ``key`` atomically (``put_stream``); returns (size, sha256)."""
        return self.put_stream(key, [data])

    def put_file(self, key: str, source: Path, *, move: bool = False) -> tuple[int, str]:
        """Store ``source`` under ``key`` atomically; returns (size, sha256). With ``move``, a source on
        the store's filesystem is renamed into place instead of copied, and any other source is deleted
        once copied.
        """
        source = Path(source)
        path = self._path(key)
        if move and source.stat().st_dev == self.root.stat().st_dev:
            size, sha = file_digest(source)
            tmp = self._tmp_for(path)
            os.replace(source, tmp)
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            self._commit(tmp, path)
            return size, sha
        with open(source, "rb") as fh:
            result = self.put_stream(key, iter(lambda: fh.read(CHUNK), b""))
        if move:
            source.unlink(missing_ok=True)
        return result

    def local_path(self, key: str) -> Path:
        """The file of ``key`` under the root (it need not exist); ``InvalidInput`` for a bad key."""
        return self._path(key)

    def exists(self, key: str) -> bool:
        """Whether ``key`` is a stored file."""
        return self._path(key).is_file()

    def open(self, key: str) -> BinaryIO:
        """The file of ``key``, opened for binary reading; ``FileNotFoundError`` if absent."""
        return open(self._path(key), "rb")

    def delete_prefix(self, prefix: str) -> None:
        """Remove the directory or file of ``prefix``; nothing when there is none."""
        path = self._path(prefix)
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        elif path.exists():
            path.unlink(missing_ok=True)

    def list(self, prefix: str) -> list[str]:
        """The keys of the files under ``prefix``, sorted; names starting with a dot (files being written)
        are left out.
        """
        path = self._path(prefix)
        if not path.is_dir():
            return []
        return sorted(
            p.relative_to(self.root).as_posix()
            for p in path.rglob("*")
            if p.is_file() and not p.name.startswith(".")
        )

    def stat(self, key: str) -> tuple[int, str]:
        """(size, sha256) of the file of ``key``, read in full; ``FileNotFoundError`` if absent."""
        path = self._path(key)
        if not path.is_file():
            raise FileNotFoundError(key)
        return file_digest(path)

    def iter_range(
        self, key: str, start: int = 0, end: int | None = None, chunk: int = CHUNK
    ) -> Iterator[bytes]:
        """The bytes ``[start, end)`` of the file of ``key`` (``end`` None: to the end), in chunks."""
        with open(self._path(key), "rb") as fh:
            fh.seek(start)
            left = None if end is None else end - start
            while left is None or left > 0:
                data = fh.read(chunk if left is None else min(chunk, left))
                if not data:
                    return
                if left is not None:
                    left -= len(data)
                yield data

    def publish(self, source_prefix: str, dest_prefix: str) -> dict:
        """Copy (each file atomically) then write the manifest last; an already published set
        is returned unchanged (first publisher wins).
        """
        return publish_set(
            self, source_prefix, dest_prefix, lambda src, dest: self.put_file(dest, self._path(src))
        )

    def read_manifest(self, prefix: str) -> dict | None:
        """The manifest published under ``prefix``, or None while nothing is published."""
        path = self._path(f"{prefix}/{MANIFEST}")
        return json.loads(path.read_bytes()) if path.is_file() else None

    def check(self) -> None:
        """Write and delete a probe object; raises the filesystem's error when the root is not writable."""
        key = f"_ready/{uuid.uuid4().hex}"
        self.put_bytes(key, b"ok")
        self.delete_prefix(key)


def file_digest(path: Path) -> tuple[int, str]:
    """(size, sha256) of the file at ``path``, read in chunks."""
    digest, size = hashlib.sha256(), 0
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(CHUNK), b""):
            digest.update(chunk)
            size += len(chunk)
    return size, digest.hexdigest()


def iter_file(path: Path, chunk: int = CHUNK) -> Iterator[bytes]:
    """The bytes of the file at ``path``, in chunks of ``chunk`` bytes."""
    with open(path, "rb") as fh:
        yield from iter(lambda: fh.read(chunk), b"")


def input_key(job_id: str, filename: str) -> str:
    """The key of a job's input file: ``inputs/<job>/<safe file name>``."""
    return f"inputs/{job_id}/{safe_name(filename, 'scan')}"


def attempt_prefix(job_id: str, attempt: int, owner: str) -> str:
    """The prefix one attempt of a job writes under: ``jobs/<job>/attempts/<nnn>-<owner>``, so two
    deliveries of the same job never write the same keys.
    """
    return f"jobs/{job_id}/attempts/{attempt:03d}-{owner[:12]}"


def job_prefix(job_id: str) -> str:
    """The prefix of everything stored for a job: ``jobs/<job>``."""
    return f"jobs/{job_id}"


def upload_prefix(upload_id: str) -> str:
    """The prefix of a resumable upload's parts and assembled file: ``uploads/<upload>``."""
    return f"uploads/{upload_id}"


def safe_name(filename: str | None, default: str) -> str:
    """A file name safe as one path component (keeps the extension, which readers use as a hint)."""
    name = PurePosixPath((filename or "").replace("\\", "/")).name
    name = "".join(c if c.isalnum() or c in "._-" else "_" for c in name).lstrip(".")
    return name[:128] or default
