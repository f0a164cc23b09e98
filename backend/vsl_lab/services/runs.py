"""Run queries: filter, sort and page with a stable cursor; time series; compare; tags and notes."""

from __future__ import annotations

import base64
import io
import json
import math
import re
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import (
    ColumnElement,
    Select,
    Text,
    and_,
    cast,
    func,
    literal,
    select,
    tuple_,
    update,
)
from sqlalchemy.orm import Session, sessionmaker

from vsl_lab import filters
from vsl_lab.db.models import RUN_JSON_COLUMNS, QueueItem, Run
from vsl_lab.errors import Invalid, NotFound
from vsl_lab.services import audit
from vsl_lab.services.artifacts import SeriesStore

MAX_SERIES_VALUES = 5_000_000
TAG_RE = re.compile(r"^[A-Za-z0-9_.\-]{1,32}$")


def _encode_cursor(value: Any, run_id: int) -> str:
    if isinstance(value, datetime):
        value = {"t": value.isoformat()}
    raw = json.dumps({"v": value, "id": run_id}).encode()
    return base64.urlsafe_b64encode(raw).decode()


def _cursor_value(value: Any, field: str) -> Any:
    """The cursor's sort value, checked against the type of the field sorted by."""
    if value is None:
        return None
    if field in filters.TIME:
        if not isinstance(value, dict) or not isinstance(value.get("t"), str):
            raise TypeError("a time cursor holds {'t': iso}")
        return filters.to_utc_naive(datetime.fromisoformat(value["t"]))
    if field in filters.TEXT:
        if not isinstance(value, str):
            raise TypeError("a text cursor holds a string")
        value.encode("utf-8")  # lone surrogates cannot be compared with stored text
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError("a number cursor holds a number")
    if not math.isfinite(value) or abs(value) > 2**62:
        raise ValueError("out of range")
    return value


def _decode_cursor(cursor: str, field: str) -> tuple[Any, int]:
    try:
        data = json.loads(base64.urlsafe_b64decode(cursor.encode()))
        if not isinstance(data, dict):
            raise TypeError("a cursor is an object")
        run_id = data["id"]
        if isinstance(run_id, bool) or not isinstance(run_id, int) or \
                not 0 <= run_id <= 2**62:
            raise ValueError("id out of range")
        return _cursor_value(data["v"], field), run_id
    except (ValueError, KeyError, TypeError, OverflowError, RecursionError) as exc:
        raise Invalid("cursor is not one this server issued for this sort; start again "
                      "without it", [{"path": "cursor",
                                      "message": "a next_cursor from the previous page"}]
                      ) from exc


def _segments(column: Any, desc: bool, cursor: tuple[Any, int] | None
              ) -> list[tuple[ColumnElement[bool], list[Any]]]:
    """The WHERE and ORDER BY of each part of the page order after ``cursor``.

    The order is SQLite's own, (column, id) with NULLs as the smallest values — nulls first
    ascending, last descending — split into a non-null part (a row-value comparison that an
    index on the column serves in order) and a null part (served by id).
    """
    by_value = [column.desc(), Run.id.desc()] if desc else [column.asc(), Run.id.asc()]
    by_id = [Run.id.desc()] if desc else [Run.id.asc()]
    nulls, present = column.is_(None), column.is_not(None)
    if cursor is None:
        parts = [(present, by_value), (nulls, by_id)]
        return parts if desc else parts[::-1]
    value, run_id = cursor
    if value is None:  # inside the null part
        after_id = Run.id < run_id if desc else Run.id > run_id
        rest = [] if desc else [(present, by_value)]
        return [(and_(nulls, after_id), by_id), *rest]
    key, at = tuple_(column, Run.id), tuple_(literal(value), literal(run_id))
    after = key < at if desc else key > at
    return [(after, by_value), *([(nulls, by_id)] if desc else [])]


def list_runs(session: Session, filter_text: str, sort: str, limit: int,
              cursor: str | None, offset: int = 0) -> tuple[list[Run], int, str | None]:
    """A page of runs, the total count matching the filter, and the next page's cursor
    (``offset``: skip that many matching runs first, instead of a cursor)."""
    return _page(session, select(Run), filter_text, sort, limit, cursor, orm=True,
                 offset=offset)


PAGE_COLUMNS = tuple(c.name for c in Run.__table__.c)
"""The columns :func:`list_page` reads, in the table's order (those of ``RUN_JSON_COLUMNS``
as their stored JSON text)."""
_PAGE_SELECT = select(*(cast(Run.__table__.c[n], Text).label(n) if n in RUN_JSON_COLUMNS
                        else Run.__table__.c[n] for n in PAGE_COLUMNS))


def list_page(session: Session, filter_text: str, sort: str, limit: int,
              cursor: str | None, offset: int = 0, *, count: bool = True,
              max_limit: int = 1000) -> tuple[list[dict[str, Any]], int, str | None]:
    """:func:`list_runs` as one dict per run (keys :data:`PAGE_COLUMNS`), the JSON columns as
    their stored text, for an answer serialised without loading ORM objects (``count=False``:
    the count is not queried and reads -1, for a reader that walks every page)."""
    return _page(session, _PAGE_SELECT, filter_text, sort, limit, cursor, offset=offset,
                 count=count, max_limit=max_limit)


def _page(session: Session, source: Select[Any], filter_text: str, sort: str, limit: int,
          cursor: str | None, orm: bool = False, offset: int = 0, count: bool = True,
          max_limit: int = 1000) -> tuple[list[Any], int, str | None]:
    """The rows of ``source`` (``select(Run)`` with ``orm``, else columns of the runs) on one
    page, the total count matching the filter, and the next page's cursor."""
    if not 1 <= limit <= max_limit:
        raise Invalid(f"limit must be in [1, {max_limit}], got {limit}",
                      [{"path": "limit", "message": f"1 to {max_limit}"}])
    if offset and cursor:
        raise Invalid("give a cursor or an offset, not both (offset=40 is page 3 of 20)",
                      [{"path": "offset", "message": "0 with a cursor"}])
    cond = filters.parse(filter_text)
    name, desc = filters.sort_key(sort)
    column = filters.FIELDS[name]
    base = source if cond is None else source.where(cond)
    matching = select(Run.id) if cond is None else select(Run.id).where(cond)
    total = (session.scalar(select(func.count()).select_from(matching.subquery())) or 0
             ) if count else -1
    by_id = [Run.id.desc() if desc else Run.id.asc()]
    if offset:
        cursor = _cursor_at(session, cond, name, desc, offset)
        if cursor is None:
            return [], int(total), None
    parts: list[tuple[ColumnElement[bool], list[Any]]]
    if name == "id":
        run_id = _decode_cursor(cursor, name)[1] if cursor else None
        where = Run.id.is_not(None) if run_id is None else (
            Run.id < run_id if desc else Run.id > run_id)
        parts = [(where, by_id)]
    else:
        parts = _segments(column, desc, _decode_cursor(cursor, name) if cursor else None)
    rows: list[Any] = []
    for where, order in parts:
        if len(rows) > limit:
            break
        query = base.where(where).order_by(*order).limit(limit + 1 - len(rows))
        rows += session.scalars(query) if orm else [  # plain rows: no ORM loading
            dict(zip(PAGE_COLUMNS, row, strict=True))
            for row in session.connection().execute(query).all()]
    next_cursor = None
    if len(rows) > limit:
        rows = rows[:limit]
        last = rows[-1]
        next_cursor = (_encode_cursor(getattr(last, name), last.id) if orm
                       else _encode_cursor(last[name], last["id"]))
    return rows, int(total), next_cursor


def _cursor_at(session: Session, cond: ColumnElement[bool] | None, name: str, desc: bool,
               offset: int) -> str | None:
    """The cursor of the ``offset``-th matching run in the page order (None past the end):
    a page by number read as the keyset page after it. Only (value, id) pairs are sorted to
    find it — an index serves them — never whole rows."""
    column = filters.FIELDS[name]
    by = [] if name == "id" else [column.desc().nulls_last() if desc
                                  else column.asc().nulls_first()]  # NULLs the smallest
    keys = select(column, Run.id) if cond is None else select(column, Run.id).where(cond)
    row = session.execute(keys.order_by(*by, Run.id.desc() if desc else Run.id.asc())
                          .offset(offset - 1).limit(1)).first()
    return None if row is None else _encode_cursor(row[0], row[1])


def get_run(session: Session, run_id: int) -> Run:
    run = session.get(Run, run_id)
    if run is None:
        raise NotFound(f"no run with id {run_id}")
    return run


COMPARE_MAX = 500
"""Most runs one compare takes (ids or a filter's matches)."""


def compare(session: Session, ids: list[int] | None = None, filter_text: str | None = None,
            sort: str = "id") -> list[Run]:
    """The runs to compare: exactly these ids (in their order), or every run a filter matches
    (sorted by ``sort``); never more than :data:`COMPARE_MAX`."""
    if (ids is None) == (filter_text is None):
        raise Invalid("give either ids (e.g. ids=1,2,3) or a filter (e.g. filter=kind = 'impact')",
                      [{"path": "ids", "message": "ids or filter, not both and not neither"}])
    if filter_text is not None:
        rows, count, _ = list_runs(session, filter_text, sort, COMPARE_MAX, None)
        if count > COMPARE_MAX:
            raise Invalid(f"the filter matches {count} runs; compare takes at most {COMPARE_MAX}: "
                          "narrow the filter", [{"path": "filter", "message": "narrower filter"}])
        return rows
    assert ids is not None
    if not 1 <= len(ids) <= COMPARE_MAX or any(not 1 <= i <= 2**62 for i in ids):
        raise Invalid(f"give 1 to {COMPARE_MAX} run ids (each ≥ 1) to compare",
                      [{"path": "ids", "message": f"1 to {COMPARE_MAX} ids"}])
    runs = {r.id: r for r in session.scalars(select(Run).where(Run.id.in_(ids)))}
    missing = [i for i in ids if i not in runs]
    if missing:
        raise NotFound(f"no runs with ids {missing}")
    return [runs[i] for i in dict.fromkeys(ids)]


def queue_items_of(session: Session, run_ids: list[int]) -> dict[int, int]:
    """The queue item that produced each run (run id → item id), for the runs that have one."""
    if not run_ids:
        return {}
    rows = session.execute(select(QueueItem.run_id, QueueItem.id)
                           .where(QueueItem.run_id.in_(run_ids)))
    return {int(r): int(i) for r, i in rows if r is not None}


def annotate(factory: sessionmaker[Session], run_id: int, tags: list[str] | None,
             note: str | None, actor: str) -> Run:
    """Set a run's tags and/or note (the only parts of a run that change after it ends)."""
    if tags is not None:
        bad = [t for t in tags if not TAG_RE.match(t)]
        if bad or len(tags) > 50:
            raise Invalid(f"tags must be 1–32 characters of letters, digits, '_', '.', '-' "
                          f"(at most 50); bad: {bad[:3]}", [{"path": "tags",
                                                            "message": "e.g. 'paper-fig14'"}])
    if note is not None and len(note) > 10_000:
        raise Invalid("note must be at most 10 000 characters", [{"path": "note",
                                                                  "message": "≤ 10 000 chars"}])
    with factory.begin() as session:
        run = get_run(session, run_id)
        if tags is not None:
            run.tags = sorted(set(tags))
        if note is not None:
            run.note = note
        audit.record(session, actor, "annotate", str(run_id))
    return run


BULK_MAX = 100_000
"""Most runs one bulk change of tags reaches."""


def selection(ids: list[int] | None, filter_text: str | None) -> ColumnElement[bool] | None:
    """The condition on runs of a bulk change: the runs of ``ids``, or every run
    ``filter_text`` matches (None: every run); exactly one of the two must be given."""
    if (ids is None) == (filter_text is None):
        raise Invalid("give either ids (e.g. [1, 2, 3]) or a filter (e.g. kind = 'impact')",
                      [{"path": "ids", "message": "ids or filter, not both and not neither"}])
    return Run.id.in_(ids) if ids is not None else filters.parse(filter_text or "")


def tag_many(factory: sessionmaker[Session], ids: list[int] | None, filter_text: str | None,
             add: list[str], remove: list[str], actor: str) -> int:
    """Add ``add`` and remove ``remove`` from the tags of the runs of ``ids`` or of every run
    ``filter_text`` matches, in one transaction, audited once; the number of runs reached."""
    cond = selection(ids, filter_text)
    bad = [t for t in [*add, *remove] if not TAG_RE.match(t)]
    if bad or not (add or remove):
        raise Invalid(f"add or remove 1–32 characters of letters, digits, '_', '.', '-'; "
                      f"bad: {bad[:3]}", [{"path": "add", "message": "e.g. ['paper-fig14']"}])
    with factory.begin() as session:
        matching = select(Run) if cond is None else select(Run).where(cond)
        n = session.scalar(select(func.count()).select_from(matching.subquery())) or 0
        if n > BULK_MAX:
            raise Invalid(f"the change would reach {n} runs, more than {BULK_MAX}: narrow the "
                          "filter", [{"path": "filter", "message": "narrower filter"}])
        ids_tags = select(Run.id, Run.tags)
        if cond is not None:
            ids_tags = ids_tags.where(cond)
        changed: list[dict[str, Any]] = []
        for run_id, old in session.execute(ids_tags.order_by(Run.id)):
            tags = sorted((set(old) | set(add)) - set(remove))
            if len(tags) > 50:
                raise Invalid(f"run {run_id} would have {len(tags)} tags, more than 50",
                              [{"path": "add", "message": "fewer tags"}])
            if tags != list(old):
                changed.append({"id": run_id, "tags": tags})
        if changed:  # an UPDATE by primary key, executed for many rows
            session.execute(update(Run), changed)
        audit.record(session, actor, "tag_runs", filter_text if ids is None else
                     f"{len(ids)} ids", count=n, add=add, remove=remove, filter=filter_text,
                     ids=ids if ids is not None and len(ids) <= 100 else None)
    return int(n)


def _index(x: float, n: int, up: bool) -> int:
    """A sample index from a (possibly huge or infinite) float, rounded and clipped to [0, n]."""
    x = min(max(x, 0.0), float(n))
    return int(math.ceil(x) if up else math.floor(x))


def _check_size(n_rows: int, n_channels: int, decimate: int, max_values: int,
                fmt: str) -> None:
    n_out = -(-n_rows // decimate)
    values = n_out * (n_channels + 1)
    if values <= max_values:
        return
    need = -(-n_rows // max(1, max_values // (n_channels + 1)))
    other = " or format=npz, which allows more" if fmt == "json" else ""
    raise Invalid(f"that is {n_out} samples × {n_channels} channels (+ time) = {values} values, "
                  f"more than one {fmt} answer may hold ({max_values}); use decimate={need} "
                  f"or more, a shorter t_start–t_end range, fewer channels{other}",
                  [{"path": "decimate", "message": f"≥ {need} for this range and channels"}])


def series(session: Session, store: SeriesStore, run_id: int, channels: list[str] | None,
           t_start: float | None, t_end: float | None, decimate: int,
           max_values: int = MAX_SERIES_VALUES, fmt: str = "json"
           ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Time [s] and the chosen channels of a run, over [t_start, t_end], every decimate-th.

    At most ``max_values`` values (samples × (channels + 1)) are returned, else ``Invalid``
    says which decimate would do; memory stays within the answer and one stored block (a
    row group of the run's Parquet file, or one chunk of a run being recorded).
    """
    run = get_run(session, run_id)
    names = list(run.channels)
    chosen = names if not channels else channels
    unknown = [c for c in chosen if c not in names]
    if unknown:
        raise Invalid(f"unknown channels {unknown}; this run has {names}",
                      [{"path": "channels", "message": f"any of {names}"}])
    if decimate < 1:
        raise Invalid("decimate must be ≥ 1", [{"path": "decimate", "message": "integer ≥ 1"}])
    if t_start is not None and t_end is not None and t_end < t_start:
        raise Invalid("t_end must be ≥ t_start", [{"path": "t_end", "message": "≥ t_start"}])
    fs = run.sample_rate_hz or 1.0
    # samples sit on a grid of 1/fs; impact records start before the contact (t0_s < 0)
    offset = round(float((run.metrics_extra or {}).get("t0_s", 0.0)) * fs)
    n = run.n_samples
    i0 = 0 if t_start is None else _index(t_start * fs - offset - 1e-9, n, up=True)
    i1 = n if t_end is None else _index(t_end * fs - offset + 1e-9 + 1, n, up=False)
    i1 = max(i0, i1)
    _check_size(i1 - i0, len(chosen), decimate, max_values, fmt)
    data = store.read(run.kind, run.id, n, i0, i1, decimate, chosen)
    t = (offset + i0 + decimate * np.arange(data.shape[0])) / fs
    return t, {c: data[:, k] for k, c in enumerate(chosen)}


def series_csv(t: np.ndarray, channels: dict[str, np.ndarray]) -> str:
    buf = io.StringIO()
    header = ",".join(["t_s", *channels])
    np.savetxt(buf, np.column_stack([t, *channels.values()]) if len(t) else np.zeros((0, 1 + len(
        channels))), delimiter=",", header=header, comments="", fmt="%.9g")
    return buf.getvalue()


def series_npz(t: np.ndarray, channels: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    arrays: dict[str, Any] = {"t_s": t, **channels}
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()
