"""job durations: a cumulative histogram of submission-to-end seconds per terminal state, kept in
the store so that every API process serves one series that never goes down

Revision ID: 0005
Revises: 0004
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

#: the buckets as this revision made them (worker.latency.JOB_DURATION_BUCKETS at the time)
BUCKETS = (1.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0, 3600.0, 7200.0, 21600.0)
STATUSES = ("succeeded", "failed", "cancelled")


def upgrade() -> None:
    table = op.create_table(
        "c2r3d_job_durations",
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("bucket", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("le", sa.Float(), nullable=True),
        sa.Column("count", sa.BigInteger(), nullable=False),
        sa.Column("total", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("status", "bucket"),
    )
    bounds = [*BUCKETS, None]
    op.bulk_insert(
        table,
        [
            {"status": s, "bucket": i, "le": le, "count": 0, "total": 0.0}
            for s in STATUSES
            for i, le in enumerate(bounds)
        ],
    )


def downgrade() -> None:
    op.drop_table("c2r3d_job_durations")
