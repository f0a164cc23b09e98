"""pending batches: a large batch accepted at once, its items checked in the background

Revision ID: 0005_pending_batches
Revises: 0004_calibrations
Create Date: 2026-12-17 22:40:00

- ``pending_batches``: state (checking, queued, refused, failed), checked / total, the refused
  items (index, path, message), the queued item ids, who submitted it and which process checks it.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005_pending_batches"
down_revision: str | None = "0004_calibrations"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "pending_batches",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("total", sa.Integer(), nullable=False),
        sa.Column("checked", sa.Integer(), nullable=False),
        sa.Column("refused", sa.JSON(), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("item_ids", sa.JSON(), nullable=False),
        sa.Column("submitted_by", sa.String(length=64), nullable=False),
        sa.Column("checker", sa.String(length=96), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_pending_batches_state", "pending_batches", ["state"])


def downgrade() -> None:
    op.drop_index("ix_pending_batches_state", table_name="pending_batches")
    op.drop_table("pending_batches")
