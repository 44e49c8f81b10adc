"""S3-compatible artifact store (AWS S3, MinIO, Ceph RGW, ...) for workers on several machines.

Selected by ``C2R3D_ARTIFACT_URL=s3://bucket/prefix`` (``C2R3D_S3_ENDPOINT_URL`` for a non-AWS
server); credentials come from boto3's standard chain (``AWS_ACCESS_KEY_ID`` / ``AWS_SECRET_ACCESS_KEY``,
profile, instance role), never from our settings.

Decisions:

- One S3 PUT is atomic (a reader sees the old object or the whole new one), so every write is one
  PUT of a spooled, already hashed body; the SHA-256 goes into the object's metadata
  (``x-amz-meta-sha256``), so the ETag the API serves is the same as with the local backend.
- ``uploads/`` keys (resumable-upload parts, written in place by the API through
  ``local_path``) stay on the API machine's disk (``<cache_dir>/staging``): a part is never read by
  a worker; only the assembled input (``inputs/...``) goes to S3.
- ``local_path`` of any other key downloads the object once into ``<cache_dir>/cache`` (keyed by
  the S3 ETag), for the readers that need a real file (scan parsers, the stage cache).
- ``publish`` copies an attempt's objects to the final prefix and writes ``_manifest.json`` LAST,
  so a reader of the manifest only ever sees a complete set; a set already published is never
  overwritten (first publisher wins; concurrent publishers are arbitrated by the job row's lease
  guard, ``worker.jobs.finish_job``).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import uuid
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, BinaryIO
from urllib.parse import urlparse

from models.errors import InvalidInput
from worker.artifacts import CHUNK, MANIFEST, LocalArtifactStore, check_key, file_digest, publish_set

#: keys kept on the local disk of the process that writes them (see the module docstring)
LOCAL_PREFIXES = ("uploads/",)
#: objects spooled in memory up to this size before a temporary file is used
SPOOL_BYTES = 8 * 1024**2


def parse_s3_url(url: str) -> tuple[str, str]:
    """``s3://bucket/some/prefix`` -> (``bucket``, ``some/prefix``)."""
    parsed = urlparse(url)
    if parsed.scheme != "s3" or not parsed.netloc:
        raise InvalidInput(
            f"invalid artifact URL {url!r} (expected s3://bucket/prefix)", code="invalid_artifact_url"
        )
    return parsed.netloc, parsed.path.strip("/")


class S3ArtifactStore:
    """The ``ArtifactStore`` interface on an S3-compatible bucket."""

    def __init__(
        self,
        bucket: str,
        prefix: str = "",
        *,
        cache_dir: Path,
        endpoint_url: str | None = None,
        region: str | None = None,
        client=None,
    ):
        if client is None:
            import boto3  # only workers that use S3 pay the import

            client = boto3.client("s3", endpoint_url=endpoint_url, region_name=region)
        self.client = client
        self.bucket = bucket
        self.prefix = prefix.strip("/")
        self.cache_dir = Path(cache_dir).resolve()
        self.staging = LocalArtifactStore(self.cache_dir / "staging")

    def _key(self, key: str) -> str:
        check_key(key)
        return f"{self.prefix}/{key}" if self.prefix else key

    def _strip(self, full: str) -> str:
        return full[len(self.prefix) + 1 :] if self.prefix else full

    @staticmethod
    def _local(key: str) -> bool:
        return key.startswith(LOCAL_PREFIXES)

    def _missing(self, exc) -> bool:
        code = exc.response.get("Error", {}).get("Code", "")
        return code in ("404", "NoSuchKey", "NotFound")

    # -- writes --------------------------------------------------------------------------------

    def _put_spooled(self, key: str, spool: IO[bytes], size: int, sha: str) -> tuple[int, str]:
        spool.seek(0)
        self.client.upload_fileobj(
            spool, self.bucket, self._key(key), ExtraArgs={"Metadata": {"sha256": sha}}
        )
        return size, sha

    def put_stream(self, key: str, chunks: Iterable[bytes]) -> tuple[int, str]:
        """Spool ``chunks`` (in memory up to ``SPOOL_BYTES``, then a temporary file) while hashing them,
        then upload them in one PUT with the SHA-256 in the object's metadata; returns (size, sha256). An
        ``uploads/`` key is written to the local staging store instead.
        """
        if self._local(key):
            return self.staging.put_stream(key, chunks)
        self._key(key)  # refuse a bad key before reading the body
        digest, size = hashlib.sha256(), 0
        with tempfile.SpooledTemporaryFile(max_size=SPOOL_BYTES, dir=str(self._tmp_dir())) as spool:
            for chunk in chunks:
                spool.write(chunk)
                digest.update(chunk)
                size += len(chunk)
            return self._put_spooled(key, spool, size, digest.hexdigest())

    def put_bytes(self, key: str, data: bytes) -> tuple[int, str]:
        """Store ``data`` under ``key`` in one PUT (``put_stream``); returns (size, sha256)."""
        return self.put_stream(key, [data])

    def put_file(self, key: str, source: Path, *, move: bool = False) -> tuple[int, str]:
        """Upload ``source`` under ``key`` in one PUT; returns (size, sha256). With ``move`` the source
        file is deleted once uploaded.
        """
        if self._local(key):
            return self.staging.put_file(key, source, move=move)
        size, sha = file_digest(Path(source))
        with open(source, "rb") as fh:
            self._put_spooled(key, fh, size, sha)
        if move:
            Path(source).unlink(missing_ok=True)
        return size, sha

    def _tmp_dir(self) -> Path:
        path = self.cache_dir / "tmp"
        path.mkdir(parents=True, exist_ok=True)
        return path

    # -- reads ---------------------------------------------------------------------------------

    def stat(self, key: str) -> tuple[int, str]:
        """(size, sha256) of an object; ``FileNotFoundError`` if absent."""
        if self._local(key):
            return self.staging.stat(key)
        from botocore.exceptions import ClientError

        try:
            head = self.client.head_object(Bucket=self.bucket, Key=self._key(key))
        except ClientError as exc:
            if self._missing(exc):
                raise FileNotFoundError(key) from None
            raise
        return int(head["ContentLength"]), head.get("Metadata", {}).get("sha256", "")

    def exists(self, key: str) -> bool:
        """Whether an object is stored under ``key`` (one HeadObject)."""
        try:
            self.stat(key)
        except FileNotFoundError:
            return False
        return True

    def open(self, key: str) -> BinaryIO:
        """The object's body as a stream (one GetObject); ``FileNotFoundError`` if absent. An ``uploads/``
        key is read from the local staging store.
        """
        if self._local(key):
            return self.staging.open(key)
        from botocore.exceptions import ClientError

        try:
            return self.client.get_object(Bucket=self.bucket, Key=self._key(key))["Body"]
        except ClientError as exc:
            if self._missing(exc):
                raise FileNotFoundError(key) from None
            raise

    def iter_range(
        self, key: str, start: int = 0, end: int | None = None, chunk: int = CHUNK
    ) -> Iterator[bytes]:
        """The bytes ``[start, end)`` of an object, streamed (one GetObject with ``Range``)."""
        if self._local(key):
            yield from self.staging.iter_range(key, start, end, chunk)
            return
        args = {"Bucket": self.bucket, "Key": self._key(key)}
        if start or end is not None:
            args["Range"] = f"bytes={start}-{'' if end is None else end - 1}"
        body = self.client.get_object(**args)["Body"]
        try:
            yield from body.iter_chunks(chunk)
        finally:
            body.close()

    def local_path(self, key: str) -> Path:
        """A local file holding the object, downloaded into the cache unless the cached copy's ETag still
        matches; for an absent object the path it would have (which does not exist). An ``uploads/`` key's
        path is the staging store's file itself.
        """
        if self._local(key):
            return self.staging.local_path(key)
        from botocore.exceptions import ClientError

        full = self._key(key)
        path = self.cache_dir.joinpath("cache", *full.split("/"))
        tag_file = path.with_name(f".{path.name}.etag")
        try:
            etag = self.client.head_object(Bucket=self.bucket, Key=full)["ETag"]
        except ClientError as exc:
            if self._missing(exc):
                return path  # like the local backend: a path that does not exist
            raise
        if path.is_file() and tag_file.is_file() and tag_file.read_text() == etag:
            return path
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
        try:
            self.client.download_file(self.bucket, full, str(tmp))
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        tag_file.write_text(etag)
        return path

    def list(self, prefix: str) -> list[str]:
        """The keys of the objects under ``prefix``, sorted; keys with a part starting with a dot are left
        out.
        """
        if self._local(prefix + "/"):
            return self.staging.list(prefix)
        keys = []
        pages = self.client.get_paginator("list_objects_v2").paginate(
            Bucket=self.bucket, Prefix=self._key(prefix) + "/"
        )
        for page in pages:
            for obj in page.get("Contents", []):
                key = self._strip(obj["Key"])
                if not any(part.startswith(".") for part in key.split("/")):
                    keys.append(key)
        return sorted(keys)

    # -- delete, publish, readiness ------------------------------------------------------------

    def delete_prefix(self, prefix: str) -> None:
        """Remove ``prefix`` (itself an object, or the objects under it), in DeleteObjects calls of at
        most 1000 keys.
        """
        if self._local(prefix + "/"):
            self.staging.delete_prefix(prefix)
            return
        full = self._key(prefix)
        keys = [full]  # the prefix may itself be one object
        pages = self.client.get_paginator("list_objects_v2").paginate(Bucket=self.bucket, Prefix=full + "/")
        for page in pages:
            keys += [obj["Key"] for obj in page.get("Contents", [])]
        for i in range(0, len(keys), 1000):  # DeleteObjects takes at most 1000 keys
            batch = [{"Key": k} for k in keys[i : i + 1000]]
            self.client.delete_objects(Bucket=self.bucket, Delete={"Objects": batch, "Quiet": True})

    def publish(self, source_prefix: str, dest_prefix: str) -> dict:
        """Copy every object under ``source_prefix`` to ``dest_prefix`` (server-side copies,
        metadata kept), then write the manifest ``{name: {key, size, sha256}}`` LAST. Returns the
        manifest in force: an already published set is returned unchanged, nothing copied.
        """

        def server_side_copy(key: str, dest: str) -> tuple[int, str]:
            source = {"Bucket": self.bucket, "Key": self._key(key)}
            self.client.copy_object(
                Bucket=self.bucket, Key=self._key(dest), CopySource=source, MetadataDirective="COPY"
            )
            return self.stat(dest)

        return publish_set(self, source_prefix, dest_prefix, server_side_copy)

    def read_manifest(self, prefix: str) -> dict | None:
        """The published set under ``prefix``, or None while nothing is published."""
        try:
            with self.open(f"{prefix}/{MANIFEST}") as body:
                return json.loads(body.read())
        except FileNotFoundError:
            return None

    def check(self) -> None:
        """Write and delete a probe object in the bucket and in the local staging store; raises botocore's
        or the filesystem's error when either cannot be written.
        """
        key = f"_ready/{uuid.uuid4().hex}"
        self.put_bytes(key, b"ok")
        self.delete_prefix(key)
        self.staging.check()
