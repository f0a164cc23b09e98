"""calibrations hold runs out of the fit to score the model on them

Revision ID: 0006_calibration_holdout
Revises: 0005_pending_batches
Create Date: 2027-01-10 12:00:00

- ``calibrations.holdout_run_ids``: which of the calibration's runs the fit did not see (the
  model is scored on them beside the nominal one). NULL on older rows: none held out.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006_calibration_holdout"
down_revision: str | None = "0005_pending_batches"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.add_column(sa.Column("holdout_run_ids", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("calibrations") as batch:
        batch.drop_column("holdout_run_ids")
