"""Export of the runs a filter matches, as CSV or Parquet, streamed in chunks of rows.

Every matching run is written, in the order of ``sort``, walking the same keyset pages as
``GET /runs`` (so a run added during the export never shifts or repeats a row); each chunk is
read in its own short session, never the request's. Parquet is written one row group per
chunk with a schema from the table's column types; CSV has one header line.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterator
from datetime import datetime
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
from sqlalchemy import Float, Integer, select
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab import filters, registry
from vsl_lab.db.models import RUN_JSON_COLUMNS, QueueItem, Run
from vsl_lab.errors import Invalid
from vsl_lab.services import runs

CHUNK_ROWS = 5000
"""Runs read per query (and rows per Parquet row group)."""
QUEUE_ITEM = "queue_item_id"
"""The queue item that produced the run: not a column of the runs, found per chunk."""
COLUMNS = (*runs.PAGE_COLUMNS, QUEUE_ITEM)
"""Every column an export may hold."""
DEFAULT = tuple(c for c in COLUMNS if c not in RUN_JSON_COLUMNS or c == "tags")
"""The columns of an export that names none: every plain column, the tags, the queue item."""
MEDIA = {"csv": "text/csv", "parquet": "application/vnd.apache.parquet"}
TIMES = registry.TIME_FIELDS


def columns_of(text: str | None) -> list[str]:
    """The export's columns from ``a,b,c`` (all of :data:`DEFAULT` when empty); unknown
    names are refused with the names that exist."""
    names = [c.strip() for c in (text or "").split(",") if c.strip()]
    if not names:
        return list(DEFAULT)
    unknown = [c for c in names if c not in COLUMNS]
    if unknown:
        raise Invalid(f"unknown columns {unknown}; an export may hold: {', '.join(COLUMNS)}",
                      [{"path": "columns", "message": "comma-separated column names"}])
    return list(dict.fromkeys(names))


def check(session: Session, filter_text: str, sort: str) -> int:
    """Validate the filter and the sort before anything is streamed; the number of runs."""
    filters.sort_key(sort)
    return runs.list_page(session, filter_text, sort, 1, None)[1]


def _queue_items(session: Session, run_ids: list[int]) -> dict[int, int]:
    """run id → queue item id for a chunk's runs: one range scan, not an IN of 5000 ids."""
    lo, hi = min(run_ids), max(run_ids)
    wanted = set(run_ids)
    rows = session.execute(select(QueueItem.run_id, QueueItem.id)
                           .where(QueueItem.run_id.between(lo, hi)))
    return {int(r): int(i) for r, i in rows if r in wanted}


def _chunks(factory: sessionmaker[Session], filter_text: str, sort: str, items: bool
            ) -> Iterator[list[dict[str, Any]]]:
    """The matching runs, a chunk at a time (with their queue item if ``items``)."""
    cursor: str | None = None
    while True:
        with factory() as session:
            rows, _, cursor = runs.list_page(session, filter_text, sort, CHUNK_ROWS, cursor,
                                             count=False, max_limit=CHUNK_ROWS)
            found = _queue_items(session, [r["id"] for r in rows]) if items and rows else {}
        if items:
            for r in rows:
                r[QUEUE_ITEM] = found.get(r["id"])
        if rows:
            yield rows
        if cursor is None:
            return


def _tags_text(value: str | None) -> str:
    return ";".join(json.loads(value)) if value else ""


def _time_text(value: datetime | None) -> str:
    return value.isoformat() if value is not None else ""


def csv_stream(factory: sessionmaker[Session], filter_text: str, sort: str,
               columns: list[str]) -> Iterator[bytes]:
    """The CSV text: a header of ``columns``, then one line per run (tags joined by ';',
    times in ISO 8601, NULL as an empty field)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    convert = [(k, _tags_text if c == "tags" else _time_text) for k, c in enumerate(columns)
               if c == "tags" or c in TIMES]
    for rows in _chunks(factory, filter_text, sort, QUEUE_ITEM in columns):
        lines = [[r[c] for c in columns] for r in rows]
        for k, text in convert:
            for line in lines:
                line[k] = text(line[k])
        writer.writerows(lines)
        yield buf.getvalue().encode()
        buf.seek(0)
        buf.truncate()
    if buf.tell():
        yield buf.getvalue().encode()


def _arrow_type(name: str) -> pa.DataType:
    if name == QUEUE_ITEM:
        return pa.int64()
    if name == "tags":
        return pa.list_(pa.string())
    if name in TIMES:
        return pa.timestamp("us", tz="UTC")
    kind = Run.__table__.c[name].type
    if isinstance(kind, Integer):
        return pa.int64()
    if isinstance(kind, Float):
        return pa.float64()
    return pa.string()


class _Sink:
    """A write-only file that hands on what was written since it was last drained."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.written = 0
        self.closed = False

    def write(self, data: bytes) -> int:
        self.parts.append(bytes(data))
        self.written += len(data)
        return len(data)

    def tell(self) -> int:
        return self.written

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True

    def drain(self) -> bytes:
        out, self.parts = b"".join(self.parts), []
        return out


def parquet_stream(factory: sessionmaker[Session], filter_text: str, sort: str,
                   columns: list[str]) -> Iterator[bytes]:
    """A Parquet file of ``columns``, one row group per chunk of runs, sent as it is written."""
    schema = pa.schema([(c, _arrow_type(c)) for c in columns])
    sink = _Sink()
    with pq.ParquetWriter(sink, schema, compression="zstd") as writer:
        for rows in _chunks(factory, filter_text, sort, QUEUE_ITEM in columns):
            table = pa.table({c: [r[c] for r in rows] if c != "tags" else
                              [json.loads(r[c]) if r[c] else [] for r in rows]
                              for c in columns}, schema=schema)
            writer.write_table(table)
            yield sink.drain()
    yield sink.drain()
