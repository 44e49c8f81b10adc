"""Tenants and API keys. Keys are random 256-bit tokens shown once; only their SHA-256 is stored
(a slow password hash buys nothing for keys with that much entropy, and lookup stays O(1)).
"""

from __future__ import annotations

import hashlib
import math
import secrets
import threading
import time

from sqlalchemy import Float, Integer, String, func, select
from sqlalchemy.orm import Mapped, Session, mapped_column

from worker.errors import RateLimited
from worker.tables import Base

KEY_PREFIX = "c2r3d_"


class ApiKey(Base):
    """An API key of a tenant: only its SHA-256 and a short hint are stored; a revoked key keeps its row
    with ``revoked_at`` set.
    """

    __tablename__ = "c2r3d_api_keys"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    tenant: Mapped[str] = mapped_column(String(64), index=True)
    key_hash: Mapped[str] = mapped_column(String(64), unique=True)
    hint: Mapped[str] = mapped_column(String(16))
    """first characters of the key, to tell keys apart in listings"""
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    revoked_at: Mapped[float | None] = mapped_column(Float, default=None)


def hash_key(key: str) -> str:
    """The stored form of an API key: its SHA-256, hex."""
    return hashlib.sha256(key.encode()).hexdigest()


def create_key(session: Session, tenant: str) -> str:
    """A new key for ``tenant`` (created on first use); returns the plaintext, which is not stored."""
    if not tenant or len(tenant) > 64:
        raise ValueError("tenant must be 1-64 characters")
    key = KEY_PREFIX + secrets.token_urlsafe(32)
    session.add(ApiKey(tenant=tenant, key_hash=hash_key(key), hint=key[:10], created_at=time.time()))
    session.commit()
    return key


def tenant_for_key(session: Session, key: str) -> str | None:
    """The tenant of an unrevoked ``key``, or None for an unknown or revoked one."""
    row = session.scalars(
        select(ApiKey).where(ApiKey.key_hash == hash_key(key), ApiKey.revoked_at.is_(None))
    ).first()
    return None if row is None else row.tenant


def any_keys(session: Session) -> bool:
    """Whether any unrevoked key exists: once one does, key-less loopback access is off
    (``service.deps.get_tenant``).
    """
    return bool(session.scalar(select(func.count()).select_from(ApiKey).where(ApiKey.revoked_at.is_(None))))


def revoke_key(session: Session, hint: str) -> int:
    """Revoke every unrevoked key whose hint is ``hint``; returns how many were revoked."""
    rows = list(session.scalars(select(ApiKey).where(ApiKey.hint == hint, ApiKey.revoked_at.is_(None))))
    for row in rows:
        row.revoked_at = time.time()
    session.commit()
    return len(rows)


class ReadLimiter:
    """Token bucket per tenant (in this API process): ``burst`` reads at once, then ``per_second``.

    Polls are cheap one-row reads but a storm of them (a client polling hundreds of jobs in a tight
    loop) takes the API's threads and the job store's connections from every other tenant; a bucket
    lets a client's occasional burst through and refuses only a sustained excess. Separate from the
    submission limiter (``service.deps.RateLimiter``, a one-minute window of POSTs).
    """

    def __init__(self, per_second: float, burst: int):
        self.per_second, self.burst = per_second, burst
        self._buckets: dict[str, tuple[float, float]] = {}
        """tenant -> (tokens left, monotonic time they were counted)"""
        self._lock = threading.Lock()

    def take(self, tenant: str) -> None:
        """Spend one read of ``tenant``; raises RateLimited (with Retry-After) when none is left."""
        now = time.monotonic()
        with self._lock:
            tokens, then = self._buckets.get(tenant, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - then) * self.per_second)
            if tokens < 1.0:
                self._buckets[tenant] = (tokens, now)
                retry = max(1, math.ceil((1.0 - tokens) / self.per_second))
                raise RateLimited(f"more than {self.per_second:g} reads per second", retry_after=retry)
            self._buckets[tenant] = (tokens - 1.0, now)
