"""job resends: the reaper's lost-message re-sends since the job was last sent, so each re-send
waits twice as long as the one before (a long queue is not re-sent every pass)

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    # NOT NULL with a server default: rows of jobs queued before the upgrade start at 0 re-sends
    with op.batch_alter_table("c2r3d_jobs") as batch_op:
        batch_op.add_column(sa.Column("resends", sa.Integer(), nullable=False, server_default="0"))


def downgrade() -> None:
    with op.batch_alter_table("c2r3d_jobs") as batch_op:
        batch_op.drop_column("resends")
