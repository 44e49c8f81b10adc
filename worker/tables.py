"""The declarative base every table of the job store is declared on (``worker.jobs``,
``worker.tenants``, ``worker.latency``); ``worker.db`` migrates and opens sessions on it.
"""

from __future__ import annotations

from sqlalchemy.orm import DeclarativeBase


class Base(DeclarativeBase):
    """Declarative base of every table of the job store."""
