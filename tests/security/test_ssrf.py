"""Webhook SSRF (issue table row 9): callback URLs aimed at loopback, private, link-local and
metadata addresses, in every spelling, are refused at submission; nothing reaches a loopback
canary; a redirect is never followed; a DNS name that answers a permitted address to the check and
an internal one afterwards (DNS rebinding) still delivers to the checked address only.
"""

from __future__ import annotations

import http.server
import socket
import threading

import httpx
import pytest

from tests.reliability.harness import scan_bytes
from worker import webhooks

pytestmark = pytest.mark.anyio


class Canary:
    """A loopback HTTP server counting every request; answers 302 to ``redirect_to`` if set."""

    def __init__(self, redirect_to: str | None = None, host: str = "127.0.0.1", port: int = 0):
        hits = self.hits = []
        hosts = self.hosts = []

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_POST(self):
                hits.append(self.path)
                hosts.append(self.headers.get("Host"))
                if redirect_to:
                    self.send_response(302)
                    self.send_header("Location", redirect_to)
                else:
                    self.send_response(200)
                self.end_headers()

            do_GET = do_POST

            def log_message(self, *args):
                pass

        self.server = http.server.HTTPServer((host, port), Handler)
        self.port = self.server.server_port
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def canary():
    c = Canary()
    yield c
    c.close()


def hostile_urls(port: int) -> list[str]:
    return [
        f"http://127.0.0.1:{port}/hook",
        f"http://localhost:{port}/hook",  # a DNS name that resolves to loopback
        f"http://[::1]:{port}/hook",
        f"http://[::ffff:127.0.0.1]:{port}/hook",  # IPv4-mapped IPv6
        f"http://127.1:{port}/hook",  # short form
        f"http://2130706433:{port}/hook",  # decimal
        f"http://0x7f000001:{port}/hook",  # hexadecimal
        f"http://0.0.0.0:{port}/hook",
        f"https://user:pass@127.0.0.1:{port}/hook",
        "http://10.0.0.1/hook",
        "http://172.16.5.4/hook",
        "http://192.168.1.1/hook",
        "http://169.254.169.254/latest/meta-data/",  # cloud metadata
        "http://[fd00:ec2::254]/latest/meta-data/",  # AWS IPv6 metadata
        "http://[fe80::1]/hook",
        "http://100.64.0.1/hook",  # carrier-grade NAT
        "http://224.0.0.1/hook",
        "http://metadata.google.internal/computeMetadata/v1/",  # does not resolve here: refused too
        f"gopher://127.0.0.1:{port}/_",
        "file:///etc/passwd",
    ]


async def test_hostile_callback_urls_are_refused_at_submission(client, canary):
    scan = scan_bytes(400)
    answers = {}
    for url in hostile_urls(canary.port):
        r = await client.post(
            "/reconstruct", files={"file": ("s.ply", scan)}, data={"method": "poisson", "callback_url": url}
        )
        answers[url] = (r.status_code, r.json()["error"]["code"] if r.status_code != 202 else None)
    assert {url: a for url, a in answers.items() if a[0] != 422} == {}
    assert {a[1] for a in answers.values()} <= {"unsafe_callback_url", "invalid_callback_url"}
    assert canary.hits == []


def test_delivery_rechecks_the_address_and_never_follows_redirects(canary):
    target = Canary()  # the internal service a redirect would point at
    bouncer = Canary(redirect_to=f"http://127.0.0.1:{target.port}/internal")
    try:
        with pytest.raises(Exception) as err:  # refused at delivery time too (not only at submission)
            webhooks.deliver(
                f"http://127.0.0.1:{canary.port}/hook", {}, secret="s", timeout=5, allow_private=False
            )
        assert getattr(err.value, "code", None) == "unsafe_callback_url"
        status = webhooks.deliver(
            f"http://127.0.0.1:{bouncer.port}/hook", {}, secret="s", timeout=5, allow_private=True
        )
        assert status == 302 and bouncer.hits == ["/hook"] and target.hits == []
    finally:
        bouncer.close()
        target.close()
    assert canary.hits == []


class RebindingResolver:
    """Stands in for ``socket.getaddrinfo``: answers ``first`` to the first lookup of ``name`` and
    ``then`` to every later one (an attacker's DNS server with a zero TTL); other names pass through.
    """

    def __init__(self, name: str, first: str, then: str):
        self.name, self.answers, self.lookups = name, [first, then], 0
        self.real = socket.getaddrinfo

    def __call__(self, host, port, *args, **kwargs):
        if host != self.name:
            return self.real(host, port, *args, **kwargs)
        address = self.answers[min(self.lookups, 1)]
        self.lookups += 1
        return [(socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP, "", (address, int(port)))]


@pytest.fixture
def rebinding_pair():
    """(receiver on 127.0.0.2, internal service on 127.0.0.3, same port): the first is allow-listed."""
    receiver = Canary(host="127.0.0.2")
    internal = Canary(host="127.0.0.3", port=receiver.port)
    yield receiver, internal
    receiver.close()
    internal.close()


def test_rebinding_dns_cannot_redirect_a_delivery_to_an_internal_address(monkeypatch, rebinding_pair):
    receiver, internal = rebinding_pair
    name = "hooks.rebind.test"
    url = f"http://{name}:{receiver.port}/hook"
    resolver = RebindingResolver(name, first="127.0.0.2", then="127.0.0.3")
    monkeypatch.setattr(socket, "getaddrinfo", resolver)
    status = webhooks.deliver(
        url, {}, secret="s", timeout=5, allow_private=False, allowed_networks=["127.0.0.2/32"]
    )
    assert status == 200 and receiver.hits == ["/hook"] and internal.hits == []
    assert resolver.lookups == 1  # resolved once, connected to the checked address
    assert receiver.hosts == [f"{name}:{receiver.port}"]  # the receiver still sees its own name

    # the same attack against a client that resolves again when it connects (what deliver did
    # before the pin): the check passes on the first answer and the POST lands on the internal one
    resolver.lookups = 0
    webhooks.check_callback_url(url, allow_private=False, allowed_networks=["127.0.0.2/32"])
    assert httpx.post(url, content=b"{}", trust_env=False).status_code == 200
    assert internal.hits == ["/hook"]


def test_a_name_that_first_answers_an_internal_address_is_refused(monkeypatch, rebinding_pair):
    receiver, internal = rebinding_pair
    name = "hooks.rebind.test"
    monkeypatch.setattr(socket, "getaddrinfo", RebindingResolver(name, first="127.0.0.3", then="127.0.0.2"))
    with pytest.raises(Exception) as err:
        webhooks.deliver(
            f"http://{name}:{receiver.port}/hook",
            {},
            secret="s",
            timeout=5,
            allow_private=False,
            allowed_networks=["127.0.0.2/32"],
        )
    assert getattr(err.value, "code", None) == "unsafe_callback_url"
    assert receiver.hits == [] and internal.hits == []


@pytest.mark.parametrize(
    "address, allowed",
    [("127.0.0.2", True), ("127.0.0.3", False), ("::ffff:127.0.0.2", True), ("10.0.0.2", False)],
)
def test_allowed_networks_admit_only_their_addresses(address, allowed):
    resolve = lambda host, port: [address]  # noqa: E731
    url = "http://hooks.allowed.test/hook"
    if allowed:
        assert webhooks.check_callback_url(
            url, allow_private=False, allowed_networks=["127.0.0.2/32"], resolve=resolve
        ) == [address]
    else:
        with pytest.raises(Exception) as err:
            webhooks.check_callback_url(
                url, allow_private=False, allowed_networks=["127.0.0.2/32"], resolve=resolve
            )
        assert getattr(err.value, "code", None) == "unsafe_callback_url"
