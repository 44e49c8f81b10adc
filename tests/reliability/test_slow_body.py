"""Slow request bodies (issue table row 11, "slow uploads time out"): raw-socket clients against a real
uvicorn that stall mid-body, or trickle a byte at a time (slowloris), get a 408 JSON error and their
connection closed within the configured bounds; their staging files are gone; a slow but honest
upload above the floor still gets its 202.
"""

from __future__ import annotations

import json
import threading
import time

import httpx
import pytest

from tests.reliability.harness import RawRequest, multipart_head, scan_bytes, slow_multipart
from tests.worker.stack import scale_out_stack

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

IDLE_S, MIN_RATE = 1.5, 200.0
"""the stack's ``body_idle_timeout_seconds`` and ``body_min_bytes_per_second``"""


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("slow-body")
    with scale_out_stack(
        tmp, workers=0, body_idle_timeout_seconds=IDLE_S, body_min_bytes_per_second=MIN_RATE
    ) as s:
        yield s


def multipart_request(stack, declared: int) -> RawRequest:
    return RawRequest(
        stack.base_url,
        "POST",
        "/reconstruct",
        {"Content-Type": "multipart/form-data; boundary=B", "Content-Length": str(declared)},
    )


def assert_timed_out(req: RawRequest, t0: float, bound_s: float) -> float:
    assert req.answered(bound_s + 5), "no answer: the server is still waiting for the body"
    elapsed = time.monotonic() - t0
    status, headers, body = req.response()
    assert status == 408, (status, body)
    assert json.loads(body)["error"]["code"] == "request_timeout"
    assert headers.get("connection") == "close"
    assert req.closed_by_server(5), "the connection stayed open after the 408"
    assert elapsed <= bound_s + 2, elapsed
    return elapsed


def staging_files(stack) -> list[str]:
    incoming = stack.data_dir / "incoming"
    return sorted(p.name for p in incoming.iterdir()) if incoming.is_dir() else []


def test_a_stalled_body_gets_408_and_its_connection_closed(stack):
    req = multipart_request(stack, declared=100_000)
    try:
        req.send(multipart_head() + b"ply\nformat binary_little_endian 1.0\n")
        t0 = time.monotonic()  # from here on the client sends nothing
        elapsed = assert_timed_out(req, t0, IDLE_S)
        assert elapsed >= IDLE_S - 0.1, elapsed
    finally:
        req.close()
    assert staging_files(stack) == []


def test_a_trickling_body_under_the_rate_floor_gets_408(stack):
    """One byte every 0.5 s never trips the idle timeout; the average-rate floor ends it."""
    req = multipart_request(stack, declared=100_000)
    done = threading.Event()

    def trickle():
        req.send(multipart_head())
        while not done.is_set() and req.send(b"x"):
            time.sleep(0.5)

    sender = threading.Thread(target=trickle)
    t0 = time.monotonic()
    sender.start()
    try:
        elapsed = assert_timed_out(req, t0, 2 * IDLE_S)
        assert elapsed >= IDLE_S - 0.1, elapsed
    finally:
        done.set()
        sender.join(timeout=10)
        req.close()
    assert staging_files(stack) == []


def test_four_slowloris_clients_at_once_are_all_cut_off_and_the_api_keeps_serving(stack):
    reqs = [multipart_request(stack, declared=100_000) for _ in range(4)]
    try:
        for req in reqs:
            req.send(multipart_head())
        t0 = time.monotonic()
        for req in reqs:
            assert_timed_out(req, t0, IDLE_S)
    finally:
        for req in reqs:
            req.close()
    assert httpx.get(f"{stack.base_url}/healthz", timeout=10).status_code == 200
    assert staging_files(stack) == []


def test_a_stalled_json_body_gets_408_too(stack):
    """``POST /uploads`` reads its body through FastAPI's own parser, not the multipart streamer."""
    req = RawRequest(
        stack.base_url, "POST", "/uploads", {"Content-Type": "application/json", "Content-Length": "200"}
    )
    try:
        req.send(b'{"filename": "scan.ply", ')
        assert_timed_out(req, time.monotonic(), IDLE_S)
    finally:
        req.close()


def test_a_slow_upload_above_the_floor_is_accepted(stack):
    """256 bytes every 50 ms (~5 kB/s, 25x the floor) for longer than the idle timeout: a 202."""
    headers, chunks = slow_multipart(scan_bytes(2000), chunk=256, pause_s=0.05)
    t0 = time.monotonic()
    with stack.client() as c:
        r = c.post("/reconstruct", content=chunks(), headers=headers)
    assert r.status_code == 202, r.text
    assert time.monotonic() - t0 > 2 * IDLE_S  # long enough for the rate floor to have been checked
    assert staging_files(stack) == []
