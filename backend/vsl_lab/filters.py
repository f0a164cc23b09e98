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
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import ColumnElement, String, and_, cast, not_, or_, true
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


MAX_ERRORS = 20
"""Most errors one answer lists (a filter of garbage need not list every character)."""


class FilterError(Invalid):
    """One mistake of a filter at a position; :func:`parse` gathers every one it finds."""

    def __init__(self, message: str, position: int | None = None) -> None:
        super().__init__(message, [{"path": "filter", "message": message,
                                    "position": position}])
        self.position = position


def _error(message: str, position: int | None = None) -> FilterError:
    return FilterError(message, position)


def _invalid(found: list[FilterError]) -> Invalid:
    """Every error of a filter in one answer: one ``errors`` entry each, in position order."""
    found = sorted(found, key=lambda e: e.position if e.position is not None else -1)
    shown = found[:MAX_ERRORS]
    more = f"; and {len(found) - MAX_ERRORS} more" if len(found) > MAX_ERRORS else ""
    message = shown[0].message if len(found) == 1 else (
        f"{len(found)} errors in the filter: " + "; ".join(
            f"{i + 1}) {e.message}" for i, e in enumerate(shown)) + more)
    return Invalid(message, [err for e in shown for err in e.errors])


def _tokens(text: str, found: list[FilterError]) -> list[Token]:
    out, pos = [], 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            found.append(_error(f"unexpected character {text[pos]!r} at position {pos}", pos))
            pos += 1
            continue
        kind = m.lastgroup or ""
        if kind != "ws":
            out.append((kind, m.group(), pos))
        pos = m.end()
    return out


def _value(kind: str, raw: str, pos: int) -> Any:
    if kind == "num":
        value = float(raw)
        if value != value or value in (float("inf"), float("-inf")):
            raise _error(f"the number at position {pos} must be finite", pos)
        return value
    if kind == "str":
        text = raw[1:-1].replace("''", "'")
        if "\x00" in text or _SURROGATE.search(text):
            raise _error(f"the string at position {pos} holds a NUL character or an unpaired "
                         "surrogate, which no stored value can contain", pos)
        return text
    low = raw.lower()
    if kind == "word" and low in ("true", "false"):
        return low == "true"
    if kind == "word" and low == "null":
        return None
    raise _error(f"expected a value at position {pos}, got {raw!r} (quote strings: 'text')", pos)


class _Parser:
    """Recursive descent over the tokens; each method returns a SQLAlchemy condition.

    A mistake does not stop the parse: it is recorded in ``found`` and the parser carries on
    (a bad condition is skipped up to the next ``and``, ``or`` or ``)``), so that one answer
    names every mistake of the filter with its position.
    """

    def __init__(self, text: str) -> None:
        self.found: list[FilterError] = []
        self.text, self.toks, self.i = text, _tokens(text, self.found), 0
        self.abandoned = False  # too deeply nested: the rest is not parsed

    def record(self, error: FilterError) -> ColumnElement[bool]:
        if not self.abandoned:
            self.found.append(error)
        return true()

    def peek(self) -> Token | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def next(self, what: str) -> Token:
        tok = self.peek()
        if tok is None:
            raise _error(f"expected {what} at position {len(self.text)}, but the filter ends "
                         "(a condition is field op value, e.g. hic15 < 20)", len(self.text))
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

    def skip(self, through_close: bool = False) -> None:
        """Past a bad condition: up to the next ``and``/``or``/``)`` outside parentheses (or
        through the ``)`` that closes a list, with ``through_close``)."""
        balance = 0
        while (tok := self.peek()) is not None:
            if tok[0] == "punct" and tok[1] == "(":
                balance += 1
            elif tok[0] == "punct" and tok[1] == ")":
                if balance == 0:
                    self.i += through_close
                    return
                balance -= 1
            elif balance == 0 and tok[0] == "word" and tok[1].lower() in ("and", "or"):
                return
            self.i += 1

    def parse(self) -> ColumnElement[bool]:
        cond = self.disjunction(0)
        while (tok := self.peek()) is not None:
            hint = "a ')' without its '('" if tok[1] == ")" else "'and', 'or' or the end"
            self.record(_error(f"expected {hint} at position {tok[2]}, got {tok[1]!r}", tok[2]))
            self.i += 1
            self.skip()
            if self.keyword("and") or self.keyword("or"):
                self.disjunction(0)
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
                self.record(_error(f"at most {MAX_DEPTH} nested parentheses "
                                   f"(position {tok[2]})", tok[2]))
                self.abandoned, self.i = True, len(self.toks)
                return true()
            self.i += 1
            cond = self.disjunction(depth + 1)
            if not self.punct(")"):
                self.record(_error(f"the '(' at position {tok[2]} is never closed", tok[2]))
            return cond
        try:
            return self.condition()
        except FilterError as exc:
            self.skip()
            return self.record(exc)

    def condition(self) -> ColumnElement[bool]:
        fk, field, fpos = self.next("a field")
        known = fk == "word" and (field in FIELDS or field == TAG_FIELD)
        if not known:
            unknown = _error(f"unknown field {field!r} at position {fpos}; fields: "
                             f"{', '.join(sorted([*FIELDS, TAG_FIELD]))}", fpos)
            if fk != "word":
                raise unknown
            self.record(unknown)  # and read on: the operator and value may be wrong too
        negate = self.keyword("not")
        if negate or self.keyword("in"):
            if negate and not self.keyword("in"):
                raise _error(f"expected 'in' after '{field} not' (position {fpos})", fpos)
            values = self.value_list()
            if not known:
                return true()
            return self.checked(lambda: _membership(field, values, negate, self.found))
        ok, op, opos = self.next("an operator")
        if ok != "op":
            raise _error(f"expected an operator (= != < <= > >= in) after {field!r} at "
                         f"position {opos}, got {op!r}", opos)
        vk, raw, vpos = self.next("a value")
        try:
            value = _value(vk, raw, vpos)
        except FilterError as exc:
            return self.record(exc)
        return self.checked(lambda: _compare(field, op, opos, value, raw, vpos)) if known \
            else true()

    def checked(self, make: Callable[[], ColumnElement[bool]]) -> ColumnElement[bool]:
        """``make()``, or its (semantic) error recorded: the structure around it was sound."""
        try:
            return make()
        except FilterError as exc:
            return self.record(exc)

    def value_list(self) -> list[tuple[Any, str, int]]:
        start = self.peek()
        if not self.punct("("):
            pos = start[2] if start else len(self.text)
            raise _error(f"'in' takes a list in parentheses, e.g. in ('PD', 'PDESO') "
                         f"(position {pos})", pos)
        values: list[tuple[Any, str, int]] = []
        while True:
            try:
                vk, raw, vpos = self.next("a value")
            except FilterError as exc:
                self.record(exc)
                return values
            try:
                value = _value(vk, raw, vpos)
                if value is None:
                    raise _error(f"null cannot be in a list (position {vpos}); use "
                                 "field = null", vpos)
                values.append((value, raw, vpos))
            except FilterError as exc:
                self.record(exc)
                if vk == "punct":  # not a value at all, e.g. in ('a',)
                    self.i -= 1
                    self.skip(through_close=True)
                    return values
            if self.punct(")"):
                return values
            if not self.punct(","):
                tok = self.peek()
                pos = tok[2] if tok else len(self.text)
                self.record(_error(f"expected ',' or ')' in the list at position {pos}", pos))
                self.skip(through_close=True)
                return values


def _checked(field: str, value: Any, raw: str, pos: int) -> Any:
    """``value`` as the column stores it: enum words canonical, times as naive UTC."""
    if field in NUMERIC:
        if not isinstance(value, float):
            raise _error(f"{field} is a number; got {raw!r} at position {pos}", pos)
        return value
    if not isinstance(value, str):
        raise _error(f"{field} is text; quote the value at position {pos}: '{raw}'", pos)
    if field in TIME:
        return parse_time(value, pos)
    if field in ENUMS:
        words = {w.lower(): w for w in ENUMS[field]}
        if value.lower() not in words:
            raise _error(f"{field} has no value {value!r} (position {pos}); its values: "
                         f"{', '.join(ENUMS[field])}", pos)
        return words[value.lower()]
    return value


def _has_tag(name: str) -> ColumnElement[bool]:
    escaped = name.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    return cast(Run.tags, String).like(f'%"{escaped}"%', escape="\\")


def _membership(field: str, values: list[tuple[Any, str, int]], negate: bool,
                found: list[FilterError]) -> ColumnElement[bool]:
    """``field [not] in (values)``; the error of each bad value is added to ``found``."""
    if field == TAG_FIELD:
        bad = [pos for v, _, pos in values if not isinstance(v, str)]
        if bad:
            raise _error(f"tag takes quoted names: tag in ('a', 'b') (position {bad[0]})",
                         bad[0])
        cond = or_(*(_has_tag(v) for v, _, _ in values))
        return not_(cond) if negate else cond
    column = FIELDS[field]
    checked = []
    for v, raw, pos in values:
        try:
            checked.append(_checked(field, v, raw, pos))
        except FilterError as exc:
            found.append(exc)
    if len(checked) < len(values) or not values:
        return true()
    return column.not_in(checked) if negate else column.in_(checked)


def _compare(field: str, op: str, opos: int, value: Any, raw: str, vpos: int
             ) -> ColumnElement[bool]:
    if field == TAG_FIELD:
        if op not in ("=", "!=") or not isinstance(value, str):
            raise _error(f"tag takes = 'name', != 'name' or in ('a', 'b') (position {opos})",
                         opos)
        return _has_tag(value) if op == "=" else not_(_has_tag(value))
    column = FIELDS[field]
    if value is None:
        if op not in ("=", "!="):
            raise _error(f"null compares only with = or != (position {opos})", opos)
        return column.is_(None) if op == "=" else column.is_not(None)
    if field in ENUMS and op not in ("=", "!="):
        raise _error(f"{field} is one of {', '.join(ENUMS[field])}: compare it with =, != "
                     f"or in (...), not {op} (position {opos})", opos)
    return getattr(column, _OPS[op])(_checked(field, value, raw, vpos))


def parse(text: str) -> ColumnElement[bool] | None:
    """A SQLAlchemy condition for ``text``; None for an empty filter."""
    if len(text) > 2000:
        raise _error("a filter may be at most 2000 characters", 2000)
    parser = _Parser(text)
    cond = parser.parse() if parser.toks else None
    if parser.found:
        raise _invalid(parser.found)
    return cond


def to_utc_naive(t: datetime) -> datetime:
    """``t`` as naive UTC, as stored; ``OverflowError`` if UTC leaves years 1–9999."""
    return t.replace(tzinfo=None) if t.tzinfo is None else t.astimezone(UTC).replace(tzinfo=None)


def parse_time(value: str, pos: int = 0) -> datetime:
    try:
        return to_utc_naive(datetime.fromisoformat(value))
    except ValueError as exc:
        raise _error(f"expected an ISO 8601 time at position {pos}, got {value!r}", pos) from exc
    except OverflowError as exc:
        raise _error(f"the time {value!r} at position {pos} is outside years 1–9999 in UTC; "
                     "use a time from 0001-01-02 to 9999-12-30", pos) from exc


def sort_key(text: str) -> tuple[str, bool]:
    """``"-hic15"`` → ("hic15", descending)."""
    desc = text.startswith("-")
    name = text.lstrip("+-")
    if name not in FIELDS:
        raise Invalid(f"cannot sort by {name!r}; fields: {', '.join(sorted(FIELDS))}",
                      [{"path": "sort", "message": "a field name, '-' for descending"}])
    return name, desc
