from __future__ import annotations

import hashlib

import pytest

from worker import jobs, uploads
from worker.db import session_scope
from worker.errors import UploadStateConflict


def test_commit_upload_assembles_parts_in_order(settings, store):
    with session_scope(settings.resolved_database_url) as s:
        upload = jobs.create_upload(s, "acme", "big.ply", 9)
        for number, data in [(2, b"def"), (1, b"abc"), (3, b"ghi")]:
            store.put_bytes(uploads.part_key(upload.id, number), data)
        assert uploads.parts_of(store, upload.id) == {1: 3, 2: 3, 3: 3}
        done = uploads.commit_upload(s, store, upload)
    assert done.status == "committed" and store.open(done.key).read() == b"abcdefghi"
    assert done.sha256 == hashlib.sha256(b"abcdefghi").hexdigest()
    assert uploads.staged_from_upload(done).key == done.key


def test_commit_upload_missing_part_or_wrong_size_conflicts(settings, store):
    with session_scope(settings.resolved_database_url) as s:
        upload = jobs.create_upload(s, "acme", "big.ply", 6)
        store.put_bytes(uploads.part_key(upload.id, 1), b"abc")
        store.put_bytes(uploads.part_key(upload.id, 3), b"ghi")
        with pytest.raises(UploadStateConflict) as err:
            uploads.commit_upload(s, store, upload)
        assert err.value.details["missing_parts"] == [2]
        store.put_bytes(uploads.part_key(upload.id, 2), b"def")
        with pytest.raises(UploadStateConflict) as err:
            uploads.commit_upload(s, store, upload)
        assert err.value.details["received_bytes"] == 9
        with pytest.raises(UploadStateConflict):
            uploads.staged_from_upload(upload)


def committed_parts(settings, store, parts: list[bytes]) -> str:
    """An open upload whose parts are all stored (committed to the database, ready to commit)."""
    with session_scope(settings.resolved_database_url) as s:
        upload = jobs.create_upload(s, "acme", "big.ply", sum(map(len, parts)))
        for number, data in enumerate(parts, 1):
            store.put_bytes(uploads.part_key(upload.id, number), data)
        return upload.id


def race(settings, store, upload_id: str, calls: list[str]) -> list[object]:
    """Run ``calls`` ("commit" / "delete") on one upload at once, each in its own thread and
    session; each call's result or typed error.
    """
    import threading

    from worker.errors import UploadNotFound

    start = threading.Barrier(len(calls))
    results: list[object] = [None] * len(calls)

    def call(i: int, name: str) -> None:
        with session_scope(settings.resolved_database_url) as s:
            upload = jobs.get_upload(s, "acme", upload_id)
            start.wait()
            try:
                if name == "commit":
                    results[i] = uploads.commit_upload(s, store, upload).key
                else:
                    uploads.delete_upload(s, store, upload)
                    results[i] = "deleted"
            except (UploadNotFound, UploadStateConflict) as err:
                results[i] = err.code

    threads = [threading.Thread(target=call, args=(i, name)) for i, name in enumerate(calls)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    return results


def test_concurrent_commits_of_one_upload_all_answer_with_one_assembled_file(settings, store):
    parts = [bytes([n]) * 200_000 for n in range(1, 9)]
    for _ in range(3):
        upload_id = committed_parts(settings, store, parts)
        keys = race(settings, store, upload_id, ["commit"] * 4)
        assert len(set(keys)) == 1 and keys[0] is not None, keys
        assert store.open(keys[0]).read() == b"".join(parts)
        # the losers' copies are gone: the upload holds its one file and no parts
        assert store.list(f"uploads/{upload_id}") == [keys[0]]


def test_a_commit_racing_a_delete_ends_committed_or_deleted_never_half(settings, store):
    parts = [bytes([n]) * 200_000 for n in range(1, 9)]
    for _ in range(4):
        upload_id = committed_parts(settings, store, parts)
        committed, deleted = race(settings, store, upload_id, ["commit", "delete"])
        with session_scope(settings.resolved_database_url) as s:
            row = s.get(jobs.Upload, upload_id)
        if deleted == "deleted":  # the delete won: the commit found nothing or came first
            assert row is None and store.list(f"uploads/{upload_id}") == []
            assert committed == "upload_not_found" or committed.startswith(f"uploads/{upload_id}/")
        else:  # the commit won: the delete saw the upload change under it
            assert deleted == "upload_changed", (committed, deleted)
            assert row.status == "committed" and store.list(f"uploads/{upload_id}") == [row.key]
            assert store.open(row.key).read() == b"".join(parts)
