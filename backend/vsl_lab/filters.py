"""The run filter language: ``kind = 'impact' and (covering = 'foam' or hic15 < 0.01)``.

Grammar (keywords in any case)::

    filter    := term ("or" term)*
    term      := factor ("and" factor)*
    factor    := "(" filter ")" | condition
    condition := field op value | field ["not"] "in" "(" value ("," value)* ")"

``and`` binds tighter than ``or``. ``op`` is one of ``= != < <= > >=``; values are numbers,
single-quoted strings (``''`` escapes a quote), ``true``/``false``, or ``null`` (with ``=`` and
``!=`` only, not in lists). A condition on a NULL column is never true (as in SQL), ``!=`` and
``not in`` included. Fields come from :mod:`vsl_lab.registry`; enum fields (``controller``,
``covering``, …) match their words case-insensitively and compare with ``= != in`` only; an
unknown word is refused with the words that exist. ``tag = 'name'`` (or ``!=``, ``in``) tests a
run's tags; ``campaign = N`` is short for ``campaign_id = N``. Values are bound as
parameters: nothing a user writes becomes SQL.
"""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import ColumnElement, String, and_, cast, not_, or_
from sqlalchemy.orm import InstrumentedAttribute

from vsl_lab import registry
from vsl_lab.db.models import Run
from vsl_lab.errors import Invalid

_ALL = (*registry.RUN_FIELDS, *registry.PARAMETERS)
CAMPAIGN = "campaign"
"""``campaign = N``: the runs of campaign N (the short name of ``campaign_id``)."""
NUMERIC = (*(p.name for p in _ALL if p.type in ("number", "integer")), *registry.METRIC_NAMES,
           CAMPAIGN)
TEXT = tuple(p.name for p in _ALL if p.type in ("enum", "string"))
ENUMS: dict[str, tuple[str, ...]] = {p.name: p.values for p in _ALL if p.values is not None}
"""The words of each enum field, as stored."""
TIME = registry.TIME_FIELDS
"""Compared with ISO 8601 strings, e.g. ``created_at >= '2026-12-01'``."""
FIELDS: dict[str, InstrumentedAttribute[Any]] = {
    name: getattr(Run, "campaign_id" if name == CAMPAIGN else name)
    for name in (*NUMERIC, *TEXT, *TIME)}
"""Every field a filter or a sort may name."""
TAG_FIELD = "tag"
MAX_DEPTH = 20
"""Most nested parentheses."""

_TOKEN = re.compile(r"""
    (?P<ws>\s+)
  | (?P<num>[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)
  | (?P<str>'(?:[^']|'')*')
  | (?P<op><=|>=|!=|=|<|>)
  | (?P<punct>[(),])
  | (?P<word>[A-Za-z_][A-Za-z0-9_]*)
""", re.VERBOSE)
_SURROGATE = re.compile("[\ud800-\udfff]")
_OPS = {"=": "__eq__", "!=": "__ne__", "<": "__lt__", "<=": "__le__", ">": "__gt__",
        ">=": "__ge__"}
Token = tuple[str, str, int]


def _error(message: str) -> Invalid:
    return Invalid(message, [{"path": "filter", "message": message}])


def _tokens(text: str) -> list[Token]:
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
        text = raw[1:-1].replace("''", "'")
        if "\x00" in text or _SURROGATE.search(text):
            raise _error(f"the string at position {pos} holds a NUL character or an unpaired "
                         "surrogate, which no stored value can contain")
        return text
    low = raw.lower()
    if kind == "word" and low in ("true", "false"):
        return low == "true"
    if kind == "word" and low == "null":
        return None
    raise _error(f"expected a value at position {pos}, got {raw!r} (quote strings: 'text')")


class _Parser:
    """Recursive descent over the tokens; each method returns a SQLAlchemy condition."""

    def __init__(self, text: str) -> None:
        self.text, self.toks, self.i = text, _tokens(text), 0

    def peek(self) -> Token | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def next(self, what: str) -> Token:
        tok = self.peek()
        if tok is None:
            raise _error(f"expected {what} at position {len(self.text)}, but the filter ends "
                         "(a condition is field op value, e.g. hic15 < 20)")
        self.i += 1
        return tok

    def keyword(self, word: str) -> bool:
        tok = self.peek()
        if tok is not None and tok[0] == "word" and tok[1].lower() == word:
            self.i += 1
            return True
        return False

    def punct(self, char: str) -> bool:
        tok = self.peek()
        if tok is not None and tok[0] == "punct" and tok[1] == char:
            self.i += 1
            return True
        return False

    def parse(self) -> ColumnElement[bool]:
        cond = self.disjunction(0)
        tok = self.peek()
        if tok is not None:
            hint = "a ')' without its '('" if tok[1] == ")" else "'and', 'or' or the end"
            raise _error(f"expected {hint} at position {tok[2]}, got {tok[1]!r}")
        return cond

    def disjunction(self, depth: int) -> ColumnElement[bool]:
        terms = [self.conjunction(depth)]
        while self.keyword("or"):
            terms.append(self.conjunction(depth))
        return terms[0] if len(terms) == 1 else or_(*terms)

    def conjunction(self, depth: int) -> ColumnElement[bool]:
        factors = [self.factor(depth)]
        while self.keyword("and"):
            factors.append(self.factor(depth))
        return factors[0] if len(factors) == 1 else and_(*factors)

    def factor(self, depth: int) -> ColumnElement[bool]:
        tok = self.peek()
        if tok is not None and tok[0] == "punct" and tok[1] == "(":
            if depth >= MAX_DEPTH:
                raise _error(f"at most {MAX_DEPTH} nested parentheses (position {tok[2]})")
            self.i += 1
            cond = self.disjunction(depth + 1)
            if not self.punct(")"):
                raise _error(f"the '(' at position {tok[2]} is never closed")
            return cond
        return self.condition()

    def condition(self) -> ColumnElement[bool]:
        fk, field, fpos = self.next("a field")
        if fk != "word" or (field not in FIELDS and field != TAG_FIELD):
            raise _error(f"unknown field {field!r} at position {fpos}; fields: "
                         f"{', '.join(sorted([*FIELDS, TAG_FIELD]))}")
        negate = self.keyword("not")
        if negate or self.keyword("in"):
            if negate and not self.keyword("in"):
                raise _error(f"expected 'in' after '{field} not' (position {fpos})")
            return _membership(field, self.value_list(), negate)
        ok, op, opos = self.next("an operator")
        if ok != "op":
            raise _error(f"expected an operator (= != < <= > >= in) after {field!r} at "
                         f"position {opos}, got {op!r}")
        vk, raw, vpos = self.next("a value")
        return _compare(field, op, opos, _value(vk, raw, vpos), raw, vpos)

    def value_list(self) -> list[tuple[Any, str, int]]:
        start = self.peek()
        if not self.punct("("):
            pos = start[2] if start else len(self.text)
            raise _error(f"'in' takes a list in parentheses, e.g. in ('PD', 'PDESO') "
                         f"(position {pos})")
        values = []
        while True:
            vk, raw, vpos = self.next("a value")
            value = _value(vk, raw, vpos)
            if value is None:
                raise _error(f"null cannot be in a list (position {vpos}); use field = null")
            values.append((value, raw, vpos))
            if self.punct(")"):
                return values
            if not self.punct(","):
                tok = self.peek()
                pos = tok[2] if tok else len(self.text)
                raise _error(f"expected ',' or ')' in the list at position {pos}")


def _checked(field: str, value: Any, raw: str, pos: int) -> Any:
    """``value`` as the column stores it: enum words canonical, times as naive UTC."""
    if field in NUMERIC:
        if not isinstance(value, float):
            raise _error(f"{field} is a number; got {raw!r} at position {pos}")
        return value
    if not isinstance(value, str):
        raise _error(f"{field} is text; quote the value at position {pos}: '{raw}'")
    if field in TIME:
        return parse_time(value, pos)
    if field in ENUMS:
        words = {w.lower(): w for w in ENUMS[field]}
        if value.lower() not in words:
            raise _error(f"{field} has no value {value!r} (position {pos}); its values: "
                         f"{', '.join(ENUMS[field])}")
        return words[value.lower()]
    return value


def _has_tag(name: str) -> ColumnElement[bool]:
    escaped = name.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    return cast(Run.tags, String).like(f'%"{escaped}"%', escape="\\")


def _membership(field: str, values: list[tuple[Any, str, int]], negate: bool
                ) -> ColumnElement[bool]:
    if field == TAG_FIELD:
        if any(not isinstance(v, str) for v, _, _ in values):
            raise _error("tag takes quoted names: tag in ('a', 'b')")
        cond = or_(*(_has_tag(v) for v, _, _ in values))
        return not_(cond) if negate else cond
    column = FIELDS[field]
    checked = [_checked(field, v, raw, pos) for v, raw, pos in values]
    return column.not_in(checked) if negate else column.in_(checked)


def _compare(field: str, op: str, opos: int, value: Any, raw: str, vpos: int
             ) -> ColumnElement[bool]:
    if field == TAG_FIELD:
        if op not in ("=", "!=") or not isinstance(value, str):
            raise _error("tag takes = 'name', != 'name' or in ('a', 'b')")
        return _has_tag(value) if op == "=" else not_(_has_tag(value))
    column = FIELDS[field]
    if value is None:
        if op not in ("=", "!="):
            raise _error(f"null compares only with = or != (position {opos})")
        return column.is_(None) if op == "=" else column.is_not(None)
    if field in ENUMS and op not in ("=", "!="):
        raise _error(f"{field} is one of {', '.join(ENUMS[field])}: compare it with =, != "
                     f"or in (...), not {op} (position {opos})")
    return getattr(column, _OPS[op])(_checked(field, value, raw, vpos))


def parse(text: str) -> ColumnElement[bool] | None:
    """A SQLAlchemy condition for ``text``; None for an empty filter."""
    if len(text) > 2000:
        raise _error("a filter may be at most 2000 characters")
    parser = _Parser(text)
    return parser.parse() if parser.toks else None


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
