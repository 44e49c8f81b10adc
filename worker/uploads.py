"""Resumable uploads: create -> PUT parts (any order, re-sendable) -> commit (assemble, check size).

A dropped connection costs at most one part: the client asks which parts are stored
(``GET /uploads/{id}``) and sends only the missing ones. Parts live under
``uploads/<id>/parts/<n>``; commit streams them in order into ``uploads/<id>/<filename>`` and
deletes them. A committed upload is used by ``POST /reconstruct`` / ``/batches`` via ``upload_id``.
"""

from __future__ import annotations

import hashlib
from pathlib import PurePosixPath

from sqlalchemy.orm import Session

from models.errors import InvalidInput
from worker import jobs
from worker.artifacts import LocalArtifactStore, iter_file, safe_name, upload_prefix
from worker.errors import UploadStateConflict
from worker.submit import StagedFile

MAX_PARTS = 10_000


def part_key(upload_id: str, number: int) -> str:
    return f"{upload_prefix(upload_id)}/parts/{number:05d}"


def parts_of(store: LocalArtifactStore, upload_id: str) -> dict[int, int]:
    """part number -> size of the parts stored so far"""
    out = {}
    for key in store.list(f"{upload_prefix(upload_id)}/parts"):
        out[int(PurePosixPath(key).name)] = store.local_path(key).stat().st_size
    return dict(sorted(out.items()))


def check_part(upload: jobs.Upload, number: int) -> None:
    if upload.status != "open":
        raise UploadStateConflict(f"upload {upload.id} is {upload.status}", details={"upload_id": upload.id})
    if not 1 <= number <= MAX_PARTS:
        raise InvalidInput(f"part numbers run from 1 to {MAX_PARTS}", code="invalid_part")


def commit_upload(session: Session, store: LocalArtifactStore, upload: jobs.Upload) -> jobs.Upload:
    """Assemble the parts in order; refuses when bytes are missing or extra."""
    if upload.status == "committed":
        return upload
    parts = parts_of(store, upload.id)
    numbers = list(parts)
    if numbers != list(range(1, len(numbers) + 1)):
        missing = sorted(set(range(1, (max(numbers) if numbers else 0) + 1)) - set(numbers))
        raise UploadStateConflict(
            "parts are missing", code="upload_incomplete", details={"missing_parts": missing[:100]}
        )
    total = sum(parts.values())
    if total != upload.size:
        raise UploadStateConflict(
            f"received {total} bytes, declared {upload.size}",
            code="upload_incomplete",
            details={"received_bytes": total, "declared_bytes": upload.size},
        )
    digest = hashlib.sha256()

    def chunks():
        for number in numbers:
            for chunk in iter_file(store.local_path(part_key(upload.id, number))):
                digest.update(chunk)
                yield chunk

    key = f"{upload_prefix(upload.id)}/{safe_name(upload.filename, 'scan')}"
    store.put_stream(key, chunks())
    store.delete_prefix(f"{upload_prefix(upload.id)}/parts")
    upload.status, upload.key, upload.sha256 = "committed", key, digest.hexdigest()
    session.commit()
    return upload


def staged_from_upload(upload: jobs.Upload) -> StagedFile:
    if upload.status != "committed" or upload.key is None:
        raise UploadStateConflict(
            f"upload {upload.id} is not committed",
            code="upload_not_committed",
            details={"upload_id": upload.id},
        )
    return StagedFile(filename=upload.filename, size=upload.size, sha256=upload.sha256 or "", key=upload.key)


def check_size(size: int, limit: int) -> None:
    if size > limit:
        from worker.errors import UploadTooLarge

        raise UploadTooLarge(limit)
