"""Disk full while uploads stream (issue table row 11, "disk full -> 507 and recovery").

Against a real uvicorn on a 6 MiB disk (``small_disk_api``: the free-space probe is a quota, the rest
is production code): a body whose Content-Length cannot fit is refused 507 before it is sent; a
chunked body that fills the disk is cut off 507 mid-stream; its partial file is removed; the job
accepted before is untouched; deleting it frees the space and the next upload is accepted. In
process: a write that fails with ENOSPC from the file system itself is the same 507.
"""

from __future__ import annotations

import errno
import hashlib
import json

import pytest

import service.uploads
from tests.reliability.harness import RawRequest, multipart_head, restart_api, scan_bytes, submit
from tests.service.conftest import anyio_backend, app, client, sender, settings  # noqa: F401
from tests.worker.helpers import stop_process
from tests.worker.stack import scale_out_stack

MIB = 1024 * 1024
QUOTA, FLOOR = 6 * MIB, 1 * MIB


def staging_files(data_dir) -> list[str]:
    incoming = data_dir / "incoming"
    return sorted(p.name for p in incoming.iterdir()) if incoming.is_dir() else []


def stored_inputs(data_dir, job_id: str) -> list[bytes]:
    folder = data_dir / "artifacts" / "inputs" / job_id
    return [p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()]


@pytest.mark.integration
@pytest.mark.timeout(240)
def test_disk_full_answers_507_removes_the_partial_upload_and_loses_nothing(tmp_path):
    with scale_out_stack(tmp_path, workers=0, min_free_disk_bytes=FLOOR) as stack:
        stop_process(stack.processes[0])  # the stack's API, replaced by the same app on a small disk
        stack.env["SMALL_DISK_QUOTA_BYTES"] = str(QUOTA)
        restart_api(stack, factory="tests.reliability.small_disk_api:create_app")
        c = stack.client()
        first = scan_bytes(120_000, seed=1)  # ~1.4 MiB binary PLY
        accepted = submit(c, first)
        assert accepted.status_code == 202, accepted.text
        job_id = accepted.json()["id"]

        # 1) a declared length that cannot fit: 507 before a byte of the body is sent
        req = RawRequest(
            stack.base_url,
            "POST",
            "/reconstruct",
            {"Content-Type": "multipart/form-data; boundary=B", "Content-Length": str(8 * MIB)},
        )
        try:
            assert req.answered(30)
            status, _, body = req.response()
        finally:
            req.close()
        assert status == 507 and json.loads(body)["error"]["code"] == "insufficient_storage", body

        # 2) a chunked body (no length to check up front) that fills the disk: 507 while streaming
        req = RawRequest(
            stack.base_url,
            "POST",
            "/reconstruct",
            {"Content-Type": "multipart/form-data; boundary=B", "Transfer-Encoding": "chunked"},
        )
        try:
            req.send_chunk(multipart_head("big.ply"))
            piece = b"\0" * (64 * 1024)
            # 64 KiB every 5 ms (~13 MB/s): slower than the server writes, so socket buffers stay
            # near empty and the bytes sent when the answer comes are close to the bytes written
            while req.sent < 10 * MIB and not req.answered(0.005) and req.send_chunk(piece):
                pass
            assert req.answered(30), "no answer after 10 MiB on a 6 MiB disk"
            sent_when_refused = req.sent
            status, _, body = req.response()
        finally:
            req.close()
        assert status == 507 and json.loads(body)["error"]["code"] == "insufficient_storage", body
        # the body never ended (no last chunk was sent): refused mid-stream, near quota - floor - used
        assert 2 * MIB < sent_when_refused < 8 * MIB, sent_when_refused
        print(f"\ndisk full: chunked upload refused 507 after {sent_when_refused / MIB:.2f} MiB sent")
        assert staging_files(stack.data_dir) == []  # the partial file is gone

        # nothing accepted is lost: the earlier job and its exact input are still there
        listing = c.get("/jobs").json()
        assert [j["id"] for j in listing["data"]] == [job_id]
        assert c.get(f"/jobs/{job_id}").json()["status"] == "queued"
        assert [hashlib.sha256(b).hexdigest() for b in stored_inputs(stack.data_dir, job_id)] == [
            hashlib.sha256(first).hexdigest()
        ]

        # recovery: freeing space (deleting the job) lets the next upload in
        assert c.delete(f"/jobs/{job_id}").status_code == 204
        again = submit(c, scan_bytes(200_000, seed=2))  # ~2.3 MiB: fits only once the first is gone
        assert again.status_code == 202, again.text
        assert staging_files(stack.data_dir) == []


class _FullDiskFile:
    """A staging file whose writes fail with ENOSPC after ``room`` bytes, as a full file system does."""

    def __init__(self, handle, room: int):
        self.handle, self.room = handle, room

    def write(self, data: bytes) -> int:
        if len(data) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room -= len(data)
        return self.handle.write(data)

    def __getattr__(self, name):
        return getattr(self.handle, name)


@pytest.mark.anyio
async def test_enospc_from_the_file_system_is_507_and_leaves_no_file(client, settings, monkeypatch):  # noqa: F811
    real_open = open

    def full_disk_open(path, mode="r", *args, **kwargs):
        handle = real_open(path, mode, *args, **kwargs)
        return _FullDiskFile(handle, room=100_000) if "w" in mode else handle

    monkeypatch.setattr(service.uploads, "open", full_disk_open, raising=False)
    r = await client.post(
        "/reconstruct", files={"file": ("s.ply", scan_bytes(20_000))}, data={"method": "poisson"}
    )
    assert r.status_code == 507, r.text
    assert r.json()["error"]["code"] == "insufficient_storage"
    assert (await client.get("/jobs")).json()["count"] == 0
    assert staging_files(settings.data_dir) == []


@pytest.mark.anyio
async def test_a_read_only_staging_folder_is_507_not_500(client, settings, monkeypatch):  # noqa: F811
    real_open = open

    def read_only_open(path, mode="r", *args, **kwargs):
        if "w" in mode:
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr(service.uploads, "open", read_only_open, raising=False)
    r = await client.post(
        "/reconstruct", files={"file": ("s.ply", scan_bytes(2_000))}, data={"method": "poisson"}
    )
    assert r.status_code == 507, r.text
    assert r.json()["error"]["code"] == "insufficient_storage" and "read-only" in r.json()["error"]["message"]
    assert (await client.get("/jobs")).json()["count"] == 0
