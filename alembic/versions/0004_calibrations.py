"""calibrations of the rig model, and the calibration each run was planned with

Revision ID: 0004_calibrations
Revises: 0003_series_to_parquet
Create Date: 2026-12-13 20:30:00

- ``calibrations``: identifications of the rig's parameters from stored runs (which runs, which
  parameters, estimates, standard errors, residuals, who and when) and which one is active.
- ``runs.calibration_id``: the calibration active when the run was claimed (NULL: nominal).
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004_calibrations"
down_revision: str | None = "0003_series_to_parquet"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "calibrations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("created_by", sa.String(length=64), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("item_id", sa.Integer(), nullable=True),
        sa.Column("filter", sa.Text(), nullable=True),
        sa.Column("run_ids", sa.JSON(), nullable=False),
        sa.Column("fit", sa.JSON(), nullable=False),
        sa.Column("note", sa.Text(), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("result", sa.JSON(), nullable=False),
        sa.Column("model", sa.JSON(), nullable=True),
        sa.Column("active", sa.Boolean(), nullable=False),
        sa.Column("activated_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("activated_by", sa.String(length=64), nullable=True),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_calibrations_status", "calibrations", ["status"])
    op.create_index("ix_calibrations_active", "calibrations", ["active"])
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("calibration_id", sa.Integer(), nullable=True))
        batch.create_index("ix_runs_calibration_id", ["calibration_id"])


def downgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.drop_index("ix_runs_calibration_id")
        batch.drop_column("calibration_id")
    op.drop_index("ix_calibrations_active", table_name="calibrations")
    op.drop_index("ix_calibrations_status", table_name="calibrations")
    op.drop_table("calibrations")
