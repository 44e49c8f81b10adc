"""Webhooks on terminal job states: HMAC-signed JSON POSTs, retried with backoff by a Celery task,
never blocking the job (the runner only *sends* the webhook task).

Signature: ``X-C2R3D-Signature: sha256=<hex HMAC-SHA256(secret, "<timestamp>.<body>")>`` with
``X-C2R3D-Timestamp: <unix seconds>``; the receiver recomputes it and rejects old timestamps.
Callbacks to loopback, private, link-local, carrier-grade NAT, multicast or reserved addresses are
refused unless ``Settings.webhook_allow_private`` or the address is in
``Settings.webhook_allowed_networks`` (a guard against server-side request forgery); the check runs
at submission and again before every delivery (DNS may change in between).

DNS rebinding: a delivery resolves the host once, checks every address it got, and connects to the
first one itself (the URL's host replaced by the address, ``Host`` and TLS SNI/certificate check
still the name), so a second resolution that answers an internal address is never made. Proxies
from the environment are not used: a proxy would resolve the name again.

Slow receivers: ``timeout`` is a deadline on the whole delivery (connect, TLS, send, the status
line, every header and the whole body), not a per-read timeout: a receiver that trickles one byte
at a time cannot hold a delivery past it. Deliveries run on their own queue and worker pool
(``worker.main``, role ``webhooks``), never in a reconstruction slot.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import json
import logging
import socket
import ssl
import time
from collections.abc import Callable, Iterable
from urllib.parse import urlsplit

import httpcore
import httpx

from models.errors import InvalidInput

log = logging.getLogger(__name__)

SIGNATURE_HEADER = "X-C2R3D-Signature"
TIMESTAMP_HEADER = "X-C2R3D-Timestamp"


def sign(secret: str, timestamp: str, body: bytes) -> str:
    """The ``X-C2R3D-Signature`` value of ``body`` sent at ``timestamp``:
    ``sha256=<hex HMAC-SHA256(secret, "<timestamp>.<body>")>``.
    """
    mac = hmac.new(secret.encode(), timestamp.encode() + b"." + body, hashlib.sha256)
    return "sha256=" + mac.hexdigest()


def verify(secret: str, timestamp: str, body: bytes, signature: str) -> bool:
    """Whether ``signature`` is the one ``sign`` gives (compared in constant time)."""
    return hmac.compare_digest(sign(secret, timestamp, body), signature)


Resolver = Callable[[str, int], list[str]]
"""(host, port) -> its addresses, in the order to try them"""


def resolve_host(host: str, port: int) -> list[str]:
    """The system resolver's addresses of ``host`` (duplicates dropped, order kept)."""
    infos = socket.getaddrinfo(host, port, proto=socket.IPPROTO_TCP)
    # a TCP lookup yields only IPv4/IPv6 socket addresses, whose first item is the address string
    return list(dict.fromkeys(str(info[4][0]) for info in infos))


def _is_public(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    return not (
        ip.is_private
        or ip.is_loopback
        or ip.is_link_local
        or ip.is_multicast
        or ip.is_reserved
        or ip.is_unspecified
        or not ip.is_global  # also shared address space 100.64.0.0/10 (carrier-grade NAT), benchmarking, ...
    )


def _is_allowed(address: str, allowed_networks: Iterable[str]) -> bool:
    ip = ipaddress.ip_address(address)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped:  # ::ffff:10.0.0.1 is 10.0.0.1
        ip = ip.ipv4_mapped
    return _is_public(address) or any(
        ip in ipaddress.ip_network(net, strict=False) for net in allowed_networks
    )


def check_callback_url(
    url: str,
    *,
    allow_private: bool,
    allowed_networks: Iterable[str] = (),
    resolve: Resolver = resolve_host,
) -> list[str]:
    """The addresses ``url``'s host resolves to, all checked; raises InvalidInput
    (code="unsafe_callback_url") for a URL the service must not call. With ``allow_private`` nothing
    is resolved (any address may be called) and the list is empty.
    """
    try:
        parts = urlsplit(url)
        port = parts.port  # raises for a non-numeric or out-of-range port
    except ValueError as exc:  # also an unclosed IPv6 bracket
        raise InvalidInput(f"callback_url is not a valid URL: {exc}", code="invalid_callback_url") from exc
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise InvalidInput(f"callback_url must be an http(s) URL, got {url!r}", code="invalid_callback_url")
    if allow_private:
        return []
    try:
        addresses = resolve(parts.hostname, port or (443 if parts.scheme == "https" else 80))
    except (socket.gaierror, UnicodeError) as exc:
        raise InvalidInput(
            f"callback host {parts.hostname!r} does not resolve", code="invalid_callback_url"
        ) from exc
    allowed = list(allowed_networks)
    blocked = sorted({a for a in addresses if not _is_allowed(a, allowed)})
    if blocked or not addresses:
        raise InvalidInput(
            f"callback_url resolves to a non-public address {blocked[0] if blocked else '(none)'}",
            code="unsafe_callback_url",
            details={"addresses": blocked},
        )
    return addresses


class DeliveryError(Exception):
    """The receiver could not be reached or answered too slowly or not in HTTP."""


class _Deadline:
    """The end of one delivery: every network operation's timeout is cut to the time left."""

    def __init__(self, seconds: float):
        self.end = time.monotonic() + seconds

    def clip(self, timeout: float | None, expired: type[Exception]) -> float:
        left = self.end - time.monotonic()
        if left <= 0:
            raise expired("the webhook delivery's deadline passed")
        return left if timeout is None else min(timeout, left)


class _DeadlineStream(httpcore.NetworkStream):
    def __init__(self, stream: httpcore.NetworkStream, deadline: _Deadline):
        self._stream, self._deadline = stream, deadline

    def read(self, max_bytes: int, timeout: float | None = None) -> bytes:
        return self._stream.read(max_bytes, self._deadline.clip(timeout, httpcore.ReadTimeout))

    def write(self, buffer: bytes, timeout: float | None = None) -> None:
        self._stream.write(buffer, self._deadline.clip(timeout, httpcore.WriteTimeout))

    def close(self) -> None:
        self._stream.close()

    def start_tls(
        self, ssl_context: ssl.SSLContext, server_hostname: str | None = None, timeout: float | None = None
    ) -> httpcore.NetworkStream:
        clipped = self._deadline.clip(timeout, httpcore.ConnectTimeout)
        return _DeadlineStream(self._stream.start_tls(ssl_context, server_hostname, clipped), self._deadline)

    def get_extra_info(self, info: str):
        return self._stream.get_extra_info(info)


class _DeadlineBackend(httpcore.NetworkBackend):
    """httpcore's blocking sockets, each operation bounded by one shared deadline."""

    def __init__(self, deadline: _Deadline):
        self._backend, self._deadline = httpcore.SyncBackend(), deadline

    def connect_tcp(self, host, port, timeout=None, local_address=None, socket_options=None):
        clipped = self._deadline.clip(timeout, httpcore.ConnectTimeout)
        stream = self._backend.connect_tcp(host, port, clipped, local_address, socket_options)
        return _DeadlineStream(stream, self._deadline)

    def connect_unix_socket(self, path, timeout=None, socket_options=None):
        raise httpcore.UnsupportedProtocol("webhooks go over TCP")

    def sleep(self, seconds: float) -> None:
        self._backend.sleep(seconds)


_NETWORK_ERRORS = (
    httpcore.TimeoutException,
    httpcore.NetworkError,
    httpcore.ProtocolError,
    httpcore.UnsupportedProtocol,
    ssl.SSLError,
    OSError,
)


def deliver(
    url: str,
    payload: dict,
    *,
    secret: str,
    timeout: float,
    allow_private: bool,
    allowed_networks: Iterable[str] = (),
    resolve: Resolver = resolve_host,
) -> int:
    """POST the payload once within ``timeout`` seconds in all; returns the HTTP status. Raises
    DeliveryError when the receiver is unreachable, too slow or not speaking HTTP, InvalidInput for
    an unsafe target.

    The host is resolved once (``resolve``) and the connection goes to the checked address; the
    response body is read (so the receiver sees a clean close) and thrown away.
    """
    addresses = check_callback_url(
        url, allow_private=allow_private, allowed_networks=allowed_networks, resolve=resolve
    )
    body = json.dumps(payload, sort_keys=True).encode()
    timestamp = str(int(time.time()))
    headers = {
        "Content-Type": "application/json",
        TIMESTAMP_HEADER: timestamp,
        SIGNATURE_HEADER: sign(secret, timestamp, body),
        "User-Agent": "c2r3d-webhook/1",
    }
    target, extensions = httpx.URL(url), {}
    if addresses:  # pin: connect to the address just checked, never to a fresh resolution of the name
        name = target.raw_host.decode("ascii")  # IDNA-encoded, as the Host header needs it
        host = f"[{name}]" if ":" in name else name
        headers["Host"] = host if target.port is None else f"{host}:{target.port}"
        if target.scheme == "https":
            extensions["sni_hostname"] = name  # TLS still sends and verifies the name, not the address
        target = target.copy_with(host=addresses[0])
    limits = {"connect": timeout, "read": timeout, "write": timeout, "pool": timeout}
    # httpcore rather than an httpx client: only a network backend sees every read, which is what a
    # whole-delivery deadline needs; httpcore follows no redirects and reads no proxy settings
    pool = httpcore.ConnectionPool(
        ssl_context=httpx.create_ssl_context(),
        network_backend=_DeadlineBackend(_Deadline(timeout)),
        max_connections=1,
    )
    try:
        with (
            pool,
            pool.stream(
                "POST",
                str(target),
                headers=list(headers.items()),
                content=body,
                extensions={"timeout": limits, **extensions},
            ) as response,
        ):
            for _ in response.iter_stream():
                pass
            return response.status
    except httpcore.TimeoutException as exc:
        raise DeliveryError(
            f"no complete answer within the {timeout:g} s deadline ({type(exc).__name__})"
        ) from exc
    except _NETWORK_ERRORS as exc:
        raise DeliveryError(f"{type(exc).__name__}: {exc}") from exc


class WebhookFailed(Exception):
    """One delivery failed (network error or non-2xx); the task retries it with backoff."""


def job_payload(job) -> dict:
    """The webhook body: the job's terminal state (artifact names, never their storage keys)."""
    return {
        "event": f"job.{job.status}",
        "job": {
            "id": job.id,
            "status": job.status,
            "tenant": job.tenant,
            "batch_id": job.batch_id,
            "method": job.method,
            "metadata": job.meta,
            "error": {"code": job.error_code, "message": job.error_message} if job.error_code else None,
            "artifacts": sorted(job.artifacts),
            "metrics": job.metrics,
            "finished_at": job.finished_at,
        },
    }


def deliver_job_webhook(job_id: str, settings, attempt: int) -> str:
    """Deliver the webhook of a finished job once; records the outcome on the row.

    Returns "delivered", "skipped" (no URL, job gone) or "refused" (unsafe target; not retried);
    raises WebhookFailed for a retryable failure.
    """
    from worker import jobs
    from worker.db import session_scope

    url = settings.resolved_database_url
    with session_scope(url) as session:
        job = jobs.find_job(session, job_id)
        if job is None or not job.callback_url:
            return "skipped"
        payload, target = job_payload(job), job.callback_url
    if not settings.webhook_secret:  # accepted while a secret was set; never sign with none
        log.error("webhook of job %s not sent: C2R3D_WEBHOOK_SECRET is not set", job_id)
        with session_scope(url) as session:
            jobs.set_webhook_state(session, job_id, "refused", attempt)
        return "refused"
    try:
        status = deliver(
            target,
            payload,
            secret=settings.webhook_secret,
            timeout=settings.webhook_timeout_seconds,
            allow_private=settings.webhook_allow_private,
            allowed_networks=settings.webhook_allowed_networks,
        )
    except InvalidInput:
        with session_scope(url) as session:
            jobs.set_webhook_state(session, job_id, "refused", attempt)
        return "refused"
    except DeliveryError as exc:
        with session_scope(url) as session:
            jobs.set_webhook_state(session, job_id, "retrying", attempt)
        raise WebhookFailed(str(exc)) from exc
    with session_scope(url) as session:
        jobs.set_webhook_state(session, job_id, "delivered" if 200 <= status < 300 else "retrying", attempt)
    if not 200 <= status < 300:
        raise WebhookFailed(f"receiver answered {status}")
    return "delivered"


def mark_webhook_failed(settings, job_id: str, attempts: int) -> None:
    """Record on the job's row that delivering its webhook was given up after ``attempts`` tries."""
    from worker import jobs
    from worker.db import session_scope

    with session_scope(settings.resolved_database_url) as session:
        jobs.set_webhook_state(session, job_id, "failed", attempts)
