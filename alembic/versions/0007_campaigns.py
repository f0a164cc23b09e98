"""campaigns: optimisations over a spec's fields, their trials, and the items and runs they own

Revision ID: 0007_campaigns
Revises: 0006_calibration_holdout
Create Date: 2027-01-12 12:00:00

- ``campaigns``: name, state (running, paused, completed, cancelled), spec, who created it,
  and the process that drives it while its lease lasts.
- ``campaign_trials``: one row per proposal (unique number per campaign), its parameters, its
  queue items and runs, values, constraint violations, the interlock's refusal, retries.
- ``queue_items.campaign_id`` and ``runs.campaign_id`` (indexed; NULL: not a campaign's).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007_campaigns"
down_revision: str | None = "0006_calibration_holdout"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "campaigns",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=128), nullable=False),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("spec", sa.JSON(), nullable=False),
        sa.Column("created_by", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("driver", sa.String(length=96), nullable=True),
        sa.Column("driver_until", sa.DateTime(timezone=True), nullable=True),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_campaigns_state", "campaigns", ["state"])
    op.create_table(
        "campaign_trials",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("state", sa.String(length=16), nullable=False),
        sa.Column("params", sa.JSON(), nullable=False),
        sa.Column("item_ids", sa.JSON(), nullable=False),
        sa.Column("run_ids", sa.JSON(), nullable=False),
        sa.Column("values", sa.JSON(), nullable=True),
        sa.Column("constraints", sa.JSON(), nullable=True),
        sa.Column("refused_field", sa.String(length=128), nullable=True),
        sa.Column("refused_message", sa.Text(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("retry_of", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(["campaign_id"], ["campaigns.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_campaign_trials_state", "campaign_trials", ["state"])
    op.create_index("ux_campaign_trials_number", "campaign_trials", ["campaign_id", "number"],
                    unique=True)
    for table in ("queue_items", "runs"):
        with op.batch_alter_table(table) as batch:
            batch.add_column(sa.Column("campaign_id", sa.Integer(), nullable=True))
            batch.create_index(f"ix_{table}_campaign_id", ["campaign_id"])


def downgrade() -> None:
    for table in ("queue_items", "runs"):
        with op.batch_alter_table(table) as batch:
            batch.drop_index(f"ix_{table}_campaign_id")
            batch.drop_column("campaign_id")
    op.drop_index("ux_campaign_trials_number", table_name="campaign_trials")
    op.drop_index("ix_campaign_trials_state", table_name="campaign_trials")
    op.drop_table("campaign_trials")
    op.drop_index("ix_campaigns_state", table_name="campaigns")
    op.drop_table("campaigns")
