"""Resumable uploads: create -> PUT parts (any order, re-sendable) -> commit (assemble, check size).

A dropped connection costs at most one part: the client asks which parts are stored
(``GET /uploads/{id}``) and sends only the missing ones. Parts live under
``uploads/<id>/parts/<n>``; commit streams them in order into ``uploads/<id>/<attempt>/<filename>``
and deletes them. A committed upload is used by ``POST /reconstruct`` / ``/batches`` via ``upload_id``.

Commits and deletes of one upload may race (a client retrying, two stations, a DELETE while a
commit runs): every change of the upload's row is a conditional statement on the state the call
read, so exactly one of the racing calls changes it and the others answer from the row they then
find (the committed upload, ``UploadNotFound`` or ``UploadStateConflict(upload_changed)``).

Parts never add up to more than the declared size (413 ``exceeds_declared_size``); ``DELETE
/uploads/{id}`` removes an upload unless a job still reads its file; an open upload expires
after ``Settings.upload_expiry_seconds``, and a tenant holds at most ``Settings.max_open_uploads``.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import PurePosixPath

from sqlalchemy import delete, update
from sqlalchemy.orm import Session

from models.errors import InvalidInput
from worker import jobs
from worker.artifacts import ArtifactStore, iter_file, safe_name, upload_prefix
from worker.errors import ExceedsDeclaredSize, RateLimited, UploadNotFound, UploadStateConflict
from worker.submit import StagedFile

MAX_PARTS = 10_000


def part_key(upload_id: str, number: int) -> str:
    """The store key of part ``number`` of an upload (zero-padded, so keys sort in part order)."""
    return f"{upload_prefix(upload_id)}/parts/{number:05d}"


def parts_of(store: ArtifactStore, upload_id: str) -> dict[int, int]:
    """Part number -> size of the parts stored so far (a part a racing commit just took is left out)"""
    out = {}
    for key in store.list(f"{upload_prefix(upload_id)}/parts"):
        try:
            out[int(PurePosixPath(key).name)] = store.local_path(key).stat().st_size
        except FileNotFoundError:
            continue
    return dict(sorted(out.items()))


def check_part(upload: jobs.Upload, number: int) -> None:
    """``UploadStateConflict`` unless the upload is still open, ``InvalidInput`` ``invalid_part`` unless
    ``number`` is between 1 and ``MAX_PARTS``.
    """
    if upload.status != "open":
        raise UploadStateConflict(f"upload {upload.id} is {upload.status}", details={"upload_id": upload.id})
    if not 1 <= number <= MAX_PARTS:
        raise InvalidInput(f"part numbers run from 1 to {MAX_PARTS}", code="invalid_part")


def check_part_fits(store: ArtifactStore, upload: jobs.Upload, number: int, part_bytes: int) -> None:
    """``ExceedsDeclaredSize`` when the stored parts (part ``number`` replaced by ``part_bytes``)
    would hold more than the upload's declared size.
    """
    others = sum(size for n, size in parts_of(store, upload.id).items() if n != number)
    if others + part_bytes > upload.size:
        raise ExceedsDeclaredSize(upload.id, upload.size, others + part_bytes)


def delete_upload(session: Session, store: ArtifactStore, upload: jobs.Upload) -> None:
    """Remove the upload, its parts and its assembled file. A committed upload whose file a job
    still reads is ``UploadStateConflict(upload_in_use)``: deleting it would lose that job's input.
    An upload committed or deleted by a racing call meanwhile is ``upload_changed`` or
    ``UploadNotFound``.
    """
    if upload.key is not None:
        users = jobs.jobs_reading(session, upload.key)
        if users:
            raise UploadStateConflict(
                f"upload {upload.id} is the input of {len(users)} job(s); delete them first",
                code="upload_in_use",
                details={"upload_id": upload.id, "job_ids": users[:100]},
            )
    upload_id = upload.id
    if not _remove(session, store, upload):
        current = _reread(session, upload_id)
        raise UploadStateConflict(
            f"upload {upload_id} became {current.status} while it was being deleted; read it again",
            code="upload_changed",
            details={"upload_id": upload_id, "status": current.status},
        )


def _remove(session: Session, store: ArtifactStore, upload: jobs.Upload) -> bool:
    """Delete the upload's row if it is still in the state ``upload`` holds, then its files;
    False (nothing removed) when a racing call changed it first. Commits.
    """
    upload_id, status = upload.id, upload.status
    statement = delete(jobs.Upload).where(jobs.Upload.id == upload_id, jobs.Upload.status == status)
    removed = (
        jobs.guarded_write(session, statement.execution_options(synchronize_session=False)).rowcount == 1
    )
    session.commit()
    if removed:
        # the row goes first: a file left without its row is only disk, a row left without its
        # file would be an upload that cannot be read
        store.delete_prefix(upload_prefix(upload_id))
        session.expunge(upload)
    return removed


def _reread(session: Session, upload_id: str) -> jobs.Upload:
    """The upload's row as it is now; ``UploadNotFound`` when it is gone."""
    current = session.get(jobs.Upload, upload_id, populate_existing=True)
    if current is None:
        raise UploadNotFound(upload_id)
    return current


def check_open_quota(session: Session, tenant: str, limit: int) -> None:
    """``RateLimited(too_many_open_uploads)`` when ``tenant`` already holds ``limit`` open uploads."""
    if jobs.open_uploads(session, tenant) >= limit:
        raise RateLimited(
            f"tenant {tenant!r} holds {limit} open uploads: commit or delete some first",
            retry_after=60,
            code="too_many_open_uploads",
        )


def sweep_expired_uploads(session: Session, store: ArtifactStore, max_age_seconds: float) -> int:
    """Delete open uploads older than ``max_age_seconds`` with their parts; returns how many."""
    expired = jobs.open_uploads_before(session, time.time() - max_age_seconds)
    return sum(_remove(session, store, upload) for upload in expired)


def commit_upload(session: Session, store: ArtifactStore, upload: jobs.Upload) -> jobs.Upload:
    """Assemble the parts in order; refuses when bytes are missing or extra. Each call assembles
    into a folder of its own, and only the call whose conditional update still finds the upload
    open keeps its file: racing commits all answer with the one committed upload, a commit racing
    a DELETE with ``UploadNotFound``.
    """
    if upload.status == "committed":
        return upload
    upload_id = upload.id
    attempt = f"{upload_prefix(upload_id)}/{jobs.new_id()}"
    try:
        key, sha256 = _assemble(store, upload, attempt)
    except (FileNotFoundError, UploadStateConflict) as err:
        store.delete_prefix(attempt)
        session.commit()  # nothing of ours is pending; the reread must see the racing call's change
        if isinstance(err, UploadStateConflict) and _reread(session, upload_id).status == "open":
            raise  # the parts are incomplete, not taken by a racing commit or delete
        return _settled(session, upload_id)
    statement = (
        update(jobs.Upload)
        .where(jobs.Upload.id == upload_id, jobs.Upload.status == "open")
        .values(status="committed", key=key, sha256=sha256)
    )
    won = jobs.guarded_write(session, statement.execution_options(synchronize_session=False)).rowcount == 1
    session.commit()
    if not won:
        store.delete_prefix(attempt)
        return _settled(session, upload_id)
    store.delete_prefix(f"{upload_prefix(upload_id)}/parts")
    return _reread(session, upload_id)


def _assemble(store: ArtifactStore, upload: jobs.Upload, attempt: str) -> tuple[str, str]:
    """The parts, checked complete, streamed in order into ``attempt``; its key and SHA-256."""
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

    key = f"{attempt}/{safe_name(upload.filename, 'scan')}"
    store.put_stream(key, chunks())
    return key, digest.hexdigest()


def _settled(session: Session, upload_id: str) -> jobs.Upload:
    """After losing a race: the upload as the winner left it (committed), or ``UploadNotFound``."""
    current = _reread(session, upload_id)
    if current.status != "committed":
        raise UploadStateConflict(
            f"upload {upload_id} changed while it was being committed; commit again",
            code="upload_changed",
            details={"upload_id": upload_id},
        )
    return current


def staged_from_upload(upload: jobs.Upload) -> StagedFile:
    """The committed upload's assembled file as the input of a job; ``UploadStateConflict``
    ``upload_not_committed`` while it is not committed.
    """
    if upload.status != "committed" or upload.key is None:
        raise UploadStateConflict(
            f"upload {upload.id} is not committed",
            code="upload_not_committed",
            details={"upload_id": upload.id},
        )
    return StagedFile(filename=upload.filename, size=upload.size, sha256=upload.sha256 or "", key=upload.key)


def check_size(size: int, limit: int) -> None:
    """``UploadTooLarge`` when a declared ``size`` is over ``limit`` bytes."""
    if size > limit:
        from worker.errors import UploadTooLarge

        raise UploadTooLarge(limit)
