"""Database engine, sessions and schema migrations of the job store (SQLite by default,
PostgreSQL in production).

The schema is owned by Alembic (``worker/migrations``): ``upgrade`` brings a database to the
newest revision, ``init_db`` does that at start-up (``Settings.database_auto_migrate``) or
refuses an out-of-date schema. A database made by ``create_all`` before migrations existed (the
tables, no ``alembic_version``) is stamped at the baseline revision, then upgraded. Concurrent
start-ups serialise on a lock: PostgreSQL's transaction-scoped advisory lock (DDL is
transactional there), a file lock beside a SQLite file.
"""

from __future__ import annotations

import fcntl
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

from sqlalchemy import Connection, Engine, create_engine, event, inspect, make_url, text
from sqlalchemy.orm import Session, sessionmaker

_ENGINES: dict[str, Engine] = {}
"""per-process engine cache (one pool per URL); emptied in forked children by ``reset_after_fork``"""


def get_engine(url: str) -> Engine:
    """One engine per database URL per process (built on first use, never at import)."""
    engine = _ENGINES.get(url)
    if engine is None:
        engine = _ENGINES[url] = _build_engine(url)
    return engine


def _build_engine(url: str) -> Engine:
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn, _record) -> None:
            # WAL lets the API read while a worker writes; the busy timeout rides out the writer lock
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.close()

        return engine
    return create_engine(url, pool_pre_ping=True, pool_size=5, max_overflow=5)


def reset_after_fork() -> None:
    """Forked worker children must not reuse the parent's pooled connections."""
    for engine in _ENGINES.values():
        engine.dispose(close=False)
    _ENGINES.clear()
    _session_factory.cache_clear()


def dispose_all() -> None:
    """Close every pooled connection (tests dropping their database call this first)."""
    for engine in _ENGINES.values():
        engine.dispose()
    _ENGINES.clear()
    _session_factory.cache_clear()


@lru_cache(maxsize=8)
def _session_factory(url: str) -> sessionmaker[Session]:
    return sessionmaker(bind=get_engine(url), expire_on_commit=False)


MIGRATIONS = Path(__file__).with_name("migrations")
#: the revision whose schema equals what ``create_all`` built before migrations existed
BASELINE = "0001"
#: key of the PostgreSQL advisory lock held while migrating (any constant shared by every process)
MIGRATION_LOCK_KEY = 0x63327233


class SchemaOutdated(RuntimeError):
    """The database is behind the code's migrations and auto-migration is off."""


def _alembic_config(connection: Connection | None = None):
    from alembic.config import Config

    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.attributes["connection"] = connection
    return config


def head_revision() -> str:
    """This code's newest migration revision (the one ``init_db`` upgrades to)."""
    from alembic.script import ScriptDirectory

    head = ScriptDirectory.from_config(_alembic_config()).get_current_head()
    assert head is not None, "the migrations ship with the code: there is always a head"
    return head


def current_revision(url: str) -> str | None:
    """The database's revision; None for an empty or pre-migration database."""
    from alembic.runtime.migration import MigrationContext

    with get_engine(url).connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


@contextmanager
def _file_lock(url: str) -> Iterator[None]:
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite" or not parsed.database or parsed.database == ":memory:":
        yield
        return
    path = Path(parsed.database)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(f".{path.name}.migrate.lock"), "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def upgrade(url: str, revision: str = "head") -> str | None:
    """Migrate the database to ``revision`` (stamping a pre-migration database at ``BASELINE``
    first); returns the revision it is at afterwards. Safe to run from many processes at once.
    """
    from alembic import command
    from alembic.runtime.migration import MigrationContext

    from worker import jobs, latency, tenants  # noqa: F401  (registers the tables on Base.metadata)

    engine = get_engine(url)
    with _file_lock(url), engine.begin() as connection:
        if connection.dialect.name == "postgresql":
            connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK_KEY})
        config = _alembic_config(connection)
        if MigrationContext.configure(connection).get_current_revision() is None and inspect(
            connection
        ).has_table("c2r3d_jobs"):
            command.stamp(config, BASELINE)
        command.upgrade(config, revision)
        return MigrationContext.configure(connection).get_current_revision()


def init_db(url: str, *, auto_migrate: bool | None = None) -> None:
    """Make the job store usable at start-up: upgrade its schema to the newest migration, or (with
    ``auto_migrate`` false; None: ``Settings.database_auto_migrate`` of this process) raise
    ``SchemaOutdated`` unless it is already there.
    """
    if auto_migrate is None:
        from worker.settings import get_settings

        auto_migrate = get_settings().database_auto_migrate
    if auto_migrate:
        upgrade(url)
        return
    current, head = current_revision(url), head_revision()
    if current != head:
        raise SchemaOutdated(
            f"the job store's schema is at revision {current or 'none'}, the code needs {head}: "
            "run `c2r3d db upgrade` (or set C2R3D_DATABASE_AUTO_MIGRATE=true)"
        )


@contextmanager
def session_scope(url: str) -> Iterator[Session]:
    """A session that commits on success and rolls back on error."""
    session = _session_factory(url)()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()
