"""worker leases, rig leases and commands: many API and worker processes on one database

Revision ID: 0002_worker_leases
Revises: 0001
Create Date: 2026-12-13 17:30:00

- ``workers``: one row per worker process (host, pid, rig, heartbeat, lease expiry, the rig's
  last status); an item whose worker's lease expired is recovered as ``interrupted``.
- ``rig_leases``: a bridged rig is driven by exactly one worker, the holder of its lease.
- ``commands``: abort, e-stop, reset and resume sent by any API process to the worker that
  must obey, with the worker's answer (e.g. whether the rig confirmed the stop).
- ``queue_items.worker_id``: the worker that claimed the item.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002_worker_leases"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "workers",
        sa.Column("id", sa.String(length=32), nullable=False),
        sa.Column("host", sa.String(length=255), nullable=False),
        sa.Column("pid", sa.Integer(), nullable=False),
        sa.Column("rig", sa.String(length=255), nullable=False),
        sa.Column("rig_mode", sa.String(length=64), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("heartbeat_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("lease_expires_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("stopped_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("status", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("workers", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_workers_lease_expires_at"), ["lease_expires_at"],
                              unique=False)
    op.create_table(
        "rig_leases",
        sa.Column("rig", sa.String(length=255), nullable=False),
        sa.Column("worker_id", sa.String(length=32), nullable=False),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("rig"),
    )
    op.create_table(
        "commands",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("action", sa.String(length=16), nullable=False),
        sa.Column("worker_id", sa.String(length=32), nullable=False),
        sa.Column("item_id", sa.Integer(), nullable=True),
        sa.Column("actor", sa.String(length=64), nullable=False),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("done_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("result", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("commands", schema=None) as batch_op:
        batch_op.create_index("ix_commands_worker_state", ["worker_id", "state"], unique=False)
    with op.batch_alter_table("queue_items", schema=None) as batch_op:
        batch_op.add_column(sa.Column("worker_id", sa.String(length=32), nullable=True))
        batch_op.create_index(batch_op.f("ix_queue_items_worker_id"), ["worker_id"],
                              unique=False)


def downgrade() -> None:
    with op.batch_alter_table("queue_items", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_queue_items_worker_id"))
        batch_op.drop_column("worker_id")
    with op.batch_alter_table("commands", schema=None) as batch_op:
        batch_op.drop_index("ix_commands_worker_state")
    op.drop_table("commands")
    op.drop_table("rig_leases")
    with op.batch_alter_table("workers", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_workers_lease_expires_at"))
    op.drop_table("workers")
