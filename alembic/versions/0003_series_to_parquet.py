"""run series to Parquet: the samples leave the database for the artifact store

Revision ID: 0003_series_to_parquet
Revises: 0002_worker_leases
Create Date: 2026-12-13 17:40:00

Each run's ``run_chunks`` rows (zlib-1 float32 blocks) are decoded, written as the run's sealed
Parquet file in the artifact store (``VSL_LAB_ARTIFACTS_URL``, default ``<name>.series/``
beside the SQLite file), one run at a time so that memory stays within one run, and the table
is dropped. Runs whose chunks do not add up to ``n_samples`` keep the samples they have
(``n_samples`` is set to the count moved). Downgrade writes the blocks back (of
``DOWNGRADE_CHUNK_ROWS`` rows) and removes the files.
"""

from collections.abc import Sequence

import numpy as np
import sqlalchemy as sa
from alembic import context, op

from vsl_lab.services.artifacts import SeriesStore, default_url
from vsl_lab.services.run_sink import decode_chunk, encode_chunk

revision: str = "0003_series_to_parquet"
down_revision: str | None = "0002_worker_leases"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

DOWNGRADE_CHUNK_ROWS = 500

runs = sa.table("runs", sa.column("id", sa.Integer), sa.column("kind", sa.String),
                sa.column("channels", sa.JSON), sa.column("n_samples", sa.Integer))
chunks = sa.table("run_chunks", sa.column("run_id", sa.Integer), sa.column("seq", sa.Integer),
                  sa.column("start_index", sa.Integer), sa.column("n", sa.Integer),
                  sa.column("data", sa.LargeBinary))


def _store() -> SeriesStore:
    attributes = context.config.attributes
    url = attributes.get("artifacts_url")
    if url is None:
        from vsl_lab.settings import Settings

        db_url = op.get_bind().engine.url.render_as_string(hide_password=False)
        url = Settings().artifacts_url or default_url(attributes.get("url") or db_url)
    return SeriesStore(url)


def upgrade() -> None:
    bind = op.get_bind()
    store = _store()
    with_chunks = [r for (r,) in bind.execute(sa.select(chunks.c.run_id).distinct()
                                              .order_by(chunks.c.run_id))]
    for run_id in with_chunks:
        run = bind.execute(sa.select(runs.c.kind, runs.c.channels)
                           .where(runs.c.id == run_id)).one()
        names = list(run.channels or [])
        blocks, expected = [], 0
        for ch in bind.execute(sa.select(chunks.c.start_index, chunks.c.n, chunks.c.data)
                               .where(chunks.c.run_id == run_id).order_by(chunks.c.seq)):
            if ch.start_index != expected:  # a hole: keep the samples before it
                break
            blocks.append(decode_chunk(ch.data, ch.n, len(names)))
            expected += ch.n
        if blocks:
            store.write_run(run.kind, run_id, names, np.concatenate(blocks))
        bind.execute(sa.update(runs).where(runs.c.id == run_id).values(n_samples=expected))
    op.drop_table("run_chunks")


def downgrade() -> None:
    op.create_table(
        "run_chunks",
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("start_index", sa.Integer(), nullable=False),
        sa.Column("n", sa.Integer(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("run_id", "seq"),
    )
    bind = op.get_bind()
    store = _store()
    for run in bind.execute(sa.select(runs.c.id, runs.c.kind, runs.c.channels,
                                      runs.c.n_samples).where(runs.c.n_samples > 0)
                            .order_by(runs.c.id)).all():
        data = store.read_all(run.kind, run.id, run.n_samples, list(run.channels))
        rows = [{"run_id": run.id, "seq": k, "start_index": start,
                 "n": min(DOWNGRADE_CHUNK_ROWS, data.shape[0] - start),
                 "data": encode_chunk(data[start:start + DOWNGRADE_CHUNK_ROWS])}
                for k, start in enumerate(range(0, data.shape[0], DOWNGRADE_CHUNK_ROWS))]
        if rows:
            bind.execute(chunks.insert(), rows)
        bind.execute(sa.update(runs).where(runs.c.id == run.id)
                     .values(n_samples=data.shape[0]))
        store.delete_run(run.kind, run.id)
