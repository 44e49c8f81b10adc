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
