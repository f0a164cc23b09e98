"""The run filter language: ``kind = 'impact' and covering = 'foam' and hic15 < 20``.

Grammar: ``condition (and condition)*``; a condition is ``field op value`` with op one of
``= != < <= > >=``; values are numbers, single-quoted strings (``''`` escapes a quote),
``true``/``false``, or ``null`` (with ``=`` and ``!=`` only). Fields are a fixed whitelist of the
run's summary columns, and values are bound as parameters: nothing a user writes becomes SQL.
"""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import ColumnElement, String, and_, cast
from sqlalchemy.orm import InstrumentedAttribute

from vsl_lab.db.models import Run
from vsl_lab.errors import Invalid

NUMERIC = ("id", "target_angle_rad", "v_max_rad_s", "a_max_rad_s2", "j_max_rad_s3",
           "impact_speed_m_s", "seed", "duration_s", "hic15", "hic15_first_phase",
           "peak_force_n", "peak_head_accel_g", "tip_deflection_rms_mm",
           "tracking_error_rms_rad", "tracking_error_max_rad", "peak_speed_rad_s",
           "peak_torque_nm", "n_samples", "sample_rate_hz")
TEXT = ("kind", "status", "controller", "stiffness_mode", "link_mode", "covering", "rig_mode",
        "software_version")
TIME = ("created_at", "started_at", "finished_at")
"""Compared with ISO 8601 strings, e.g. ``created_at >= '2026-12-01'``."""
FIELDS: dict[str, InstrumentedAttribute[Any]] = {name: getattr(Run, name)
                                                 for name in (*NUMERIC, *TEXT, *TIME)}
"""Every field a filter or a sort may name."""
TAG_FIELD = "tag"

_TOKEN = re.compile(r"""
    (?P<ws>\s+)
  | (?P<num>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)
  | (?P<str>'(?:[^']|'')*')
  | (?P<op><=|>=|!=|=|<|>)
  | (?P<word>[A-Za-z_][A-Za-z0-9_]*)
""", re.VERBOSE)
_OPS = {"=": "__eq__", "!=": "__ne__", "<": "__lt__", "<=": "__le__", ">": "__gt__",
        ">=": "__ge__"}


def _error(message: str) -> Invalid:
    return Invalid(message, [{"path": "filter", "message": message}])


def _tokens(text: str) -> list[tuple[str, str, int]]:
    out, pos = [], 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise _error(f"unexpected character {text[pos]!r} at position {pos}")
        kind = m.lastgroup or ""
        if kind != "ws":
            out.append((kind, m.group(), pos))
        pos = m.end()
    return out


def _value(kind: str, raw: str, pos: int) -> Any:
    if kind == "num":
        value = float(raw)
        if value != value or value in (float("inf"), float("-inf")):
            raise _error(f"the number at position {pos} must be finite")
        return value
    if kind == "str":
        return raw[1:-1].replace("''", "'")
    low = raw.lower()
    if low in ("true", "false"):
        return low == "true"
    if low == "null":
        return None
    raise _error(f"expected a value at position {pos}, got {raw!r} (quote strings: 'text')")


def parse(text: str) -> ColumnElement[bool] | None:
    """A SQLAlchemy condition for ``text``; None for an empty filter."""
    if len(text) > 2000:
        raise _error("a filter may be at most 2000 characters")
    toks = _tokens(text)
    if not toks:
        return None
    conds: list[ColumnElement[bool]] = []
    i = 0
    while True:
        if i + 3 > len(toks):
            raise _error("each condition needs a field, an operator and a value "
                         f"(e.g. hic15 < 20); the filter ends early at position {len(text)}")
        (fk, field, fpos), (ok, op, opos), (vk, raw, vpos) = toks[i:i + 3]
        conds.append(_condition(fk, field, fpos, ok, op, opos, vk, raw, vpos))
        i += 3
        if i == len(toks):
            break
        kind, word, pos = toks[i]
        if kind != "word" or word.lower() != "and":
            raise _error(f"expected 'and' at position {pos}, got {word!r}")
        i += 1
    return and_(*conds)


def _condition(fk: str, field: str, fpos: int, ok: str, op: str, opos: int, vk: str, raw: str,
               vpos: int) -> ColumnElement[bool]:
    if fk != "word" or (field not in FIELDS and field != TAG_FIELD):
        raise _error(f"unknown field {field!r} at position {fpos}; fields: "
                     f"{', '.join(sorted([*FIELDS, TAG_FIELD]))}")
    if ok != "op":
        raise _error(f"expected an operator (= != < <= > >=) at position {opos}, got {op!r}")
    value = _value(vk, raw, vpos)
    if field == TAG_FIELD:
        if op != "=" or not isinstance(value, str):
            raise _error("tag takes only = 'name'")
        escaped = value.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
        return cast(Run.tags, String).like(f'%"{escaped}"%', escape="\\")
    column = FIELDS[field]
    if value is None:
        if op not in ("=", "!="):
            raise _error(f"null compares only with = or != (position {opos})")
        return column.is_(None) if op == "=" else column.is_not(None)
    if field in NUMERIC and not isinstance(value, float):
        raise _error(f"{field} is a number; got {raw!r} at position {vpos}")
    if field in (*TEXT, *TIME) and not isinstance(value, str):
        raise _error(f"{field} is text; quote the value at position {vpos}: '{raw}'")
    if field in TIME:
        value = parse_time(value, vpos)
    return getattr(column, _OPS[op])(value)


def to_utc_naive(t: datetime) -> datetime:
    """``t`` as naive UTC, as stored; ``OverflowError`` if UTC leaves years 1–9999."""
    return t.replace(tzinfo=None) if t.tzinfo is None else t.astimezone(UTC).replace(tzinfo=None)


def parse_time(value: str, pos: int = 0) -> datetime:
    try:
        return to_utc_naive(datetime.fromisoformat(value))
    except ValueError as exc:
        raise _error(f"expected an ISO 8601 time at position {pos}, got {value!r}") from exc
    except OverflowError as exc:
        raise _error(f"the time {value!r} at position {pos} is outside years 1–9999 in UTC; "
                     "use a time from 0001-01-02 to 9999-12-30") from exc


def sort_key(text: str) -> tuple[str, bool]:
    """``"-hic15"`` → ("hic15", descending)."""
    desc = text.startswith("-")
    name = text.lstrip("+-")
    if name not in FIELDS:
        raise Invalid(f"cannot sort by {name!r}; fields: {', '.join(sorted(FIELDS))}",
                      [{"path": "sort", "message": "a field name, '-' for descending"}])
    return name, desc
