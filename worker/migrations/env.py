"""Alembic environment of the job store: the target is ``worker.tables.Base.metadata``.

``worker.db.upgrade`` passes an open connection in ``config.attributes["connection"]`` (so the
caller's lock and engine are used); the ``alembic`` command line gets the URL from the settings.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import create_engine

from worker import jobs, latency, tenants  # noqa: F401  (registers the tables on Base.metadata)
from worker.tables import Base


def _configure_and_run(connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=Base.metadata,
        compare_type=True,
        # SQLite cannot ALTER most things in place: batch mode copies the table
        render_as_batch=connection.dialect.name == "sqlite",
    )
    with context.begin_transaction():
        context.run_migrations()


connection = context.config.attributes.get("connection")
if connection is not None:
    _configure_and_run(connection)
else:
    from worker.settings import get_settings

    url = context.config.get_main_option("sqlalchemy.url") or get_settings().resolved_database_url
    engine = create_engine(url)
    with engine.connect() as conn:
        _configure_and_run(conn)
    engine.dispose()
