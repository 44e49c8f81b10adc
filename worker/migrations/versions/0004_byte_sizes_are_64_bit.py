"""byte sizes are 64-bit: an upload's declared size and a job's input size reach 64 GiB
(``Settings.max_resumable_bytes``), past PostgreSQL's 32-bit ``integer``

Revision ID: 0004
Revises: 0003
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("c2r3d_uploads") as batch_op:
        batch_op.alter_column(
            "size", existing_type=sa.Integer(), type_=sa.BigInteger(), existing_nullable=False
        )
    with op.batch_alter_table("c2r3d_jobs") as batch_op:
        batch_op.alter_column(
            "input_bytes", existing_type=sa.Integer(), type_=sa.BigInteger(), existing_nullable=False
        )


def downgrade() -> None:
    with op.batch_alter_table("c2r3d_jobs") as batch_op:
        batch_op.alter_column(
            "input_bytes", existing_type=sa.BigInteger(), type_=sa.Integer(), existing_nullable=False
        )
    with op.batch_alter_table("c2r3d_uploads") as batch_op:
        batch_op.alter_column(
            "size", existing_type=sa.BigInteger(), type_=sa.Integer(), existing_nullable=False
        )
