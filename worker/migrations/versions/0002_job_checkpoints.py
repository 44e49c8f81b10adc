"""job checkpoints: the stages a run has completed, so a retried attempt resumes after them

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # NOT NULL with a server default: rows of jobs submitted before the upgrade get {} (nothing to resume)
    with op.batch_alter_table("c2r3d_jobs") as batch_op:
        batch_op.add_column(sa.Column("checkpoints", sa.JSON(), nullable=False, server_default="{}"))


def downgrade() -> None:
    with op.batch_alter_table("c2r3d_jobs") as batch_op:
        batch_op.drop_column("checkpoints")
