"""Webhook signing, the private-address guard, and a real delivery to a local receiver."""

from __future__ import annotations

import http.server
import json
import threading
import time

import pytest

from models.errors import InvalidInput
from tests.worker.helpers import trickling_receiver
from worker import webhooks


def test_sign_verify_roundtrip_and_tamper_detected():
    signature = webhooks.sign("s3cret", "1700000000", b'{"a":1}')
    assert webhooks.verify("s3cret", "1700000000", b'{"a":1}', signature)
    assert not webhooks.verify("s3cret", "1700000000", b'{"a":2}', signature)
    assert not webhooks.verify("other", "1700000000", b'{"a":1}', signature)


@pytest.mark.parametrize(
    "url",
    [
        "http://127.0.0.1:9/x",
        "http://10.1.2.3/x",
        "http://169.254.169.254/latest",
        "http://[::1]/x",
        "http://192.168.0.10/x",
    ],
)
def test_check_callback_url_refuses_private_addresses(url):
    with pytest.raises(InvalidInput) as err:
        webhooks.check_callback_url(url, allow_private=False)
    assert err.value.code == "unsafe_callback_url"
    webhooks.check_callback_url(url, allow_private=True)


@pytest.mark.parametrize(
    "url",
    [
        "ftp://example.com/x",
        "not a url",
        "http:///nohost",
        "http://example.com:99999/x",
        "http://example.com:port/x",
        "http://[::1/x",
    ],
)
def test_check_callback_url_refuses_non_http(url):
    with pytest.raises(InvalidInput) as err:
        webhooks.check_callback_url(url, allow_private=True)
    assert err.value.code == "invalid_callback_url"


def test_deliver_posts_signed_json_to_a_local_receiver():
    received = []

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_POST(self):
            body = self.rfile.read(int(self.headers["Content-Length"]))
            received.append((dict(self.headers), body))
            self.send_response(204)
            self.end_headers()

        def log_message(self, *args):
            pass

    server = http.server.HTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        url = f"http://127.0.0.1:{server.server_port}/hook"
        status = webhooks.deliver(url, {"event": "job.succeeded"}, secret="k", timeout=5, allow_private=True)
    finally:
        server.shutdown()
        server.server_close()
    headers, body = received[0]
    assert status == 204 and json.loads(body) == {"event": "job.succeeded"}
    assert webhooks.verify("k", headers[webhooks.TIMESTAMP_HEADER], body, headers[webhooks.SIGNATURE_HEADER])


def job_with_callback(settings, callback_url: str) -> str:
    """A queued job row of tenant acme whose webhook goes to ``callback_url``; its id."""
    from worker import jobs
    from worker.db import session_scope

    with session_scope(settings.resolved_database_url) as s:
        job_id = jobs.create_job(
            s, tenant="acme", method="poisson", input_key="k", input_format="ply", callback_url=callback_url
        ).id
        s.commit()
    return job_id


def test_deliver_job_webhook_records_retrying_then_delivered(settings):
    from worker import jobs
    from worker.db import session_scope

    answers = [500, 200]

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_POST(self):
            self.rfile.read(int(self.headers["Content-Length"]))
            self.send_response(answers.pop(0))
            self.end_headers()

        def log_message(self, *args):
            pass

    server = http.server.HTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    local = settings.model_copy(update={"webhook_allow_private": True})
    try:
        job_id = job_with_callback(settings, f"http://127.0.0.1:{server.server_port}/h")
        with pytest.raises(webhooks.WebhookFailed):
            webhooks.deliver_job_webhook(job_id, local, attempt=1)
        with session_scope(settings.resolved_database_url) as s:
            assert jobs.get_job(s, None, job_id).webhook_status == "retrying"
        assert webhooks.deliver_job_webhook(job_id, local, attempt=2) == "delivered"
        # the same URL is refused when private targets are not allowed (checked at every delivery)
        assert webhooks.deliver_job_webhook(job_id, settings, attempt=3) == "refused"
    finally:
        server.shutdown()
        server.server_close()
    with session_scope(settings.resolved_database_url) as s:
        job = jobs.get_job(s, None, job_id)
        assert (job.webhook_status, job.webhook_attempts) == ("refused", 3)


def test_deliver_job_webhook_without_a_secret_sends_nothing_and_records_refused(settings):
    from worker import jobs
    from worker.db import session_scope

    job_id = job_with_callback(settings, "https://example.com/hook")
    unsigned = settings.model_copy(update={"webhook_secret": None})

    def must_not_send(*args, **kwargs):
        raise AssertionError("a webhook was sent without a secret")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(webhooks, "deliver", must_not_send)
        assert webhooks.deliver_job_webhook(job_id, unsigned, attempt=1) == "refused"
    with session_scope(settings.resolved_database_url) as s:
        assert jobs.get_job(s, None, job_id).webhook_status == "refused"


def test_a_receiver_trickling_its_headers_cannot_hold_a_delivery_past_its_deadline():
    with trickling_receiver(interval=0.2) as receiver:
        t0 = time.monotonic()
        with pytest.raises(webhooks.DeliveryError, match="deadline"):
            webhooks.deliver(
                receiver.url, {"event": "job.succeeded"}, secret="k", timeout=1.0, allow_private=True
            )
        elapsed = time.monotonic() - t0
    # every read returned within its own timeout: only a deadline on the whole delivery stops it
    assert 0.9 < elapsed < 2.0
