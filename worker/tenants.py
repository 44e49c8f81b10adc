"""Tenants and API keys. Keys are random 256-bit tokens shown once; only their SHA-256 is stored
(a slow password hash buys nothing for keys with that much entropy, and lookup stays O(1))."""

from __future__ import annotations

import hashlib
import secrets
import time

from sqlalchemy import Float, Integer, String, func, select
from sqlalchemy.orm import Mapped, Session, mapped_column

from worker.db import Base

KEY_PREFIX = "c2r3d_"


class ApiKey(Base):
    __tablename__ = "c2r3d_api_keys"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    tenant: Mapped[str] = mapped_column(String(64), index=True)
    key_hash: Mapped[str] = mapped_column(String(64), unique=True)
    hint: Mapped[str] = mapped_column(String(16))
    """first characters of the key, to tell keys apart in listings"""
    created_at: Mapped[float] = mapped_column(Float, default=time.time)
    revoked_at: Mapped[float | None] = mapped_column(Float, default=None)


def hash_key(key: str) -> str:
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
    row = session.scalars(
        select(ApiKey).where(ApiKey.key_hash == hash_key(key), ApiKey.revoked_at.is_(None))
    ).first()
    return None if row is None else row.tenant


def any_keys(session: Session) -> bool:
    return bool(session.scalar(select(func.count()).select_from(ApiKey).where(ApiKey.revoked_at.is_(None))))


def revoke_key(session: Session, hint: str) -> int:
    rows = list(session.scalars(select(ApiKey).where(ApiKey.hint == hint, ApiKey.revoked_at.is_(None))))
    for row in rows:
        row.revoked_at = time.time()
    session.commit()
    return len(rows)
