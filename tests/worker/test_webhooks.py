"""Webhook signing, the private-address guard, and a real delivery to a local receiver."""

from __future__ import annotations

import http.server
import json
import threading

import pytest

from models.errors import InvalidInput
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


@pytest.mark.parametrize("url", ["ftp://example.com/x", "not a url", "http:///nohost"])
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
