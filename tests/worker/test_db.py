"""The job store's schema is owned by the Alembic migrations (worker/migrations): a migrated
database equals the models' metadata on SQLite and PostgreSQL, a database made by create_all
before migrations existed is adopted, an old schema is refused when auto-migration is off, and
concurrent start-ups migrate once.
"""

from __future__ import annotations

import threading

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect, text

from tests.worker.helpers import postgres_database
from worker import db, jobs, latency, tenants  # noqa: F401  (tables registered on Base.metadata)
from worker.tables import Base


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.integration)])
def empty_url(request, tmp_path):
    """The URL of an empty database (a SQLite file, or a throw-away PostgreSQL database)."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'jobs.sqlite3'}"
        db.dispose_all()
        return
    with postgres_database() as url:
        yield url


def schema_differences(url: str) -> list:
    with db.get_engine(url).connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        return compare_metadata(context, Base.metadata)


def test_migrations_build_exactly_the_models_schema(empty_url):
    assert db.upgrade(empty_url) == db.head_revision()
    assert schema_differences(empty_url) == []


def test_the_comparison_sees_a_schema_that_differs_from_the_models(empty_url):
    db.upgrade(empty_url, "0001")  # the baseline lacks Job.checkpoints (0002) and Job.resends (0003)
    differences = schema_differences(empty_url)
    assert sorted(d[3].name for d in differences if d[0] == "add_column") == ["checkpoints", "resends"]


def test_a_create_all_database_from_before_migrations_is_adopted_with_its_rows(empty_url):
    db.upgrade(empty_url, "0001")
    with db.get_engine(empty_url).begin() as connection:  # what create_all made: no alembic_version
        connection.execute(text("DROP TABLE alembic_version"))
    with db.session_scope(empty_url) as session:  # a job of the old schema
        session.execute(
            text(
                "INSERT INTO c2r3d_jobs (id, tenant, status, stage, progress, method, options, metadata,"
                " input_key, input_name, input_format, input_bytes, input_sha256, estimate, attempts,"
                " max_attempts, cancel_requested, error_details, timings, metrics, artifacts,"
                " webhook_attempts, created_at, updated_at) VALUES ('old', 'acme', 'succeeded', 'done',"
                " 1.0, 'poisson', '{}', '{}', 'inputs/old/a.ply', 'a.ply', 'ply', 1, '', '{}', 1, 3,"
                " false, '{}', '{}', '{}', '{}', 0, 0, 0)"
            )
        )
    assert db.current_revision(empty_url) is None
    db.init_db(empty_url, auto_migrate=True)
    assert db.current_revision(empty_url) == db.head_revision() and schema_differences(empty_url) == []
    with db.session_scope(empty_url) as session:
        old = jobs.get_job(session, "acme", "old")
        assert old.status == "succeeded" and old.checkpoints == {}


def test_an_old_schema_is_refused_when_auto_migration_is_off(empty_url):
    db.upgrade(empty_url, "0001")
    with pytest.raises(db.SchemaOutdated, match="c2r3d db upgrade"):
        db.init_db(empty_url, auto_migrate=False)
    db.upgrade(empty_url)
    db.init_db(empty_url, auto_migrate=False)  # at the newest revision: accepted


def test_downgrade_to_the_baseline_and_back(empty_url):
    db.upgrade(empty_url)
    db.upgrade(empty_url, "head")  # idempotent
    from alembic import command

    with db.get_engine(empty_url).begin() as connection:
        command.downgrade(db._alembic_config(connection), "0001")
    columns = {c["name"] for c in inspect(db.get_engine(empty_url)).get_columns("c2r3d_jobs")}
    assert "checkpoints" not in columns
    db.upgrade(empty_url)
    assert schema_differences(empty_url) == []


def test_concurrent_start_ups_migrate_once(empty_url):
    errors, revisions = [], []

    def start():
        try:
            revisions.append(db.upgrade(empty_url))
        except Exception as exc:
            errors.append(exc)

    threads = [threading.Thread(target=start) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    assert errors == [] and revisions == [db.head_revision()] * 4
    assert schema_differences(empty_url) == []
