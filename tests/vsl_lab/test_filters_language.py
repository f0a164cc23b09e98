"""The filter language's or, parentheses, in/not in and enum words, against a plain-Python
evaluation of random seeded expressions over the same rows (SQLite and PostgreSQL)."""

from __future__ import annotations

import random
from typing import Any

import pytest
from fastapi.testclient import TestClient

from vsl_lab import registry
from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import Run
from vsl_lab.errors import Invalid
from vsl_lab.services.runs import list_runs

ENUMS = {p.name: p.values for p in (*registry.PARAMETERS, *registry.RUN_FIELDS)
         if p.values is not None}
NUMS = ["hic15", "peak_force_n", "tip_deflection_rms_mm", "impact_speed_m_s", "seed",
        "duration_s"]
TAGS = ["a", "b", "paper_fig", "x%y"]
Expr = tuple[Any, ...]


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def db(tmp_path_factory, request):
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path_factory.mktemp('fl') / 'fl.sqlite3'}"
    else:
        pg = request.getfixturevalue("postgres")
        url = pg.url(pg.create_database())
    upgrade(url)
    engine = make_engine(url)
    factory = make_sessionmaker(engine)
    rng = random.Random(3)
    rows = []
    with factory.begin() as s:
        for _ in range(250):
            values: dict[str, Any] = {
                k: (None if k in ("covering", "link_mode") and rng.random() < 0.3
                    else rng.choice(v)) for k, v in ENUMS.items()}
            for name in NUMS:
                values[name] = None if rng.random() < 0.2 else round(rng.uniform(0, 5), 1)
            if values["seed"] is not None:
                values["seed"] = int(values["seed"])
            values["tags"] = sorted(rng.sample(TAGS, rng.randint(0, 2)))
            run = Run(spec={}, rig_mode="sim", software_version="t", channels=[],
                      sample_rate_hz=1.0, **values)
            s.add(run)
            rows.append(run)
        s.flush()
        snapshot = [{"id": r.id, "tags": list(r.tags),
                     **{k: getattr(r, k) for k in [*ENUMS, *NUMS]}} for r in rows]
    yield factory, snapshot
    engine.dispose()


# -- an independent evaluator over the expression tree ------------------------------------
def _holds(row: dict[str, Any], e: Expr) -> bool:
    """SQL's WHERE: a comparison with NULL is never true (with no NOT above it, treating
    unknown as false gives SQL's answer)."""
    head = e[0]
    if head == "and":
        return all(_holds(row, x) for x in e[1:])
    if head == "or":
        return any(_holds(row, x) for x in e[1:])
    _, field, op, value = e
    if field == "tag":
        inside = [v in row["tags"] for v in (value if isinstance(value, list) else [value])]
        return {"=": any(inside), "!=": not any(inside), "in": any(inside),
                "not in": not any(inside)}[op]
    x = row[field]
    if value is None:
        return (x is None) if op == "=" else (x is not None)
    if x is None:
        return False
    if field in ENUMS:  # words match case-insensitively
        x = x.lower()
        value = [v.lower() for v in value] if isinstance(value, list) else value.lower()
    if op == "in":
        return x in value
    if op == "not in":
        return x not in value
    return {"=": x == value, "!=": x != value, "<": x < value, "<=": x <= value,
            ">": x > value, ">=": x >= value}[op]


def _lit(value: Any, rng: random.Random) -> str:
    if value is None:
        return "null"
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    return repr(value)


def _word(value: str, rng: random.Random) -> str:
    """An enum word in a random case."""
    return "".join(c.upper() if rng.random() < 0.5 else c.lower() for c in value)


def _condition(rng: random.Random) -> Expr:
    field = rng.choice([*ENUMS, *NUMS, "tag"])
    if field == "tag":
        op = rng.choice(["=", "!=", "in", "not in"])
        if op in ("in", "not in"):
            return ("cond", field, op, rng.sample(TAGS, rng.randint(1, 3)))
        return ("cond", field, op, rng.choice(TAGS))
    if field in ENUMS:
        op = rng.choice(["=", "!=", "in", "not in"])
        words = [_word(w, rng) for w in ENUMS[field]]
        if op in ("in", "not in"):
            return ("cond", field, op, rng.sample(words, rng.randint(1, len(words))))
        return ("cond", field, op, rng.choice([*words, None]))
    op = rng.choice(["=", "!=", "<", "<=", ">", ">=", "in", "not in"])
    if op in ("in", "not in"):
        return ("cond", field, op, [round(rng.uniform(0, 5), 1) for _ in range(3)])
    value = rng.choice([round(rng.uniform(0, 5), 1), None])
    return ("cond", field, rng.choice(["=", "!="]) if value is None else op, value)


def _tree(rng: random.Random, depth: int) -> Expr:
    if depth == 0 or rng.random() < 0.35:
        return _condition(rng)
    return (rng.choice(["and", "or"]), *(_tree(rng, depth - 1) for _ in range(rng.randint(2, 3))))


def _text(e: Expr, rng: random.Random, parent: str | None = None) -> str:
    if e[0] == "cond":
        _, field, op, value = e
        if isinstance(value, list):
            words = [_word(w, rng) for w in op.split()]
            body = f"{field} {' '.join(words)} ({', '.join(_lit(v, rng) for v in value)})"
        else:
            body = f"{field} {op} {_lit(value, rng)}"
        return f"({body})" if rng.random() < 0.1 else body
    joiner = f" {_word(e[0], rng)} "
    inner = joiner.join(_text(x, rng, e[0]) for x in e[1:])
    # an "or" inside an "and" needs its parentheses; elsewhere they are sometimes added
    if (parent == "and" and e[0] == "or") or (parent is not None and rng.random() < 0.3):
        return f"({inner})"
    return inner


def test_random_expressions_match_python(db):
    factory, rows = db
    rng = random.Random(2026)
    nonempty = 0
    for _ in range(400):
        tree = _tree(rng, 3)
        text = _text(tree, rng)
        expected = sorted(r["id"] for r in rows if _holds(r, tree))
        nonempty += bool(expected) and len(expected) < len(rows)
        with factory() as s:
            got, count, _ = list_runs(s, text, "id", 1000, None)
        assert sorted(r.id for r in got) == expected, text
        assert count == len(expected), text
    assert nonempty > 150  # the expressions are not trivially all or nothing


def test_and_binds_tighter_than_or(db):
    factory, rows = db
    text = "kind = 'motion' or kind = 'impact' and controller = 'PD'"
    expected = sorted(r["id"] for r in rows if r["kind"] == "motion"
                      or (r["kind"] == "impact" and r["controller"] == "PD"))
    with factory() as s:
        got, _, _ = list_runs(s, text, "id", 1000, None)
    assert sorted(r.id for r in got) == expected


@pytest.mark.parametrize("text, says", [
    ("controller = 'PDX'", "controller has no value 'PDX'"),
    ("covering in ('foam', 'wood')", "PD"),
    ("kind < 'motion'", "compare it with =, != or in"),
    ("colour = 'red'", "fields: "),
    ("(kind = 'motion'", "never closed"),
    ("kind = 'motion')", "')' without its '('"),
    ("kind in ('motion',)", "expected a value"),
    ("kind not 'motion'", "expected 'in'"),
    ("hic15 in 1, 2", "in parentheses"),
    ("(" * 30 + "hic15 < 1" + ")" * 30, "nested parentheses"),
    ("(" * 900 + "hic15 < 1" + ")" * 900, "nested parentheses"),
])
def test_errors_say_what_to_change(db, text, says):
    factory, _ = db
    with factory() as s, pytest.raises(Invalid) as exc:
        list_runs(s, text, "id", 10, None)
    assert exc.value.errors[0]["path"] == "filter"
    message = exc.value.message
    if says == "PD":  # the list of existing words
        assert "covering has no value 'wood'" in message and "rigid, foam" in message
    else:
        assert says in message, message


def test_api_answers_422_with_the_words_and_fields(client: TestClient) -> None:
    r = client.get("/api/v1/runs", params={"filter": "controller = 'pdesodf2'"})
    assert r.status_code == 422
    assert "PD, PDESO, PDESODF" in r.json()["message"]
    assert r.json()["errors"][0]["path"] == "filter"
    r = client.get("/api/v1/runs", params={"filter": "rig_mode = 'sim\x00'"})
    assert r.status_code == 422 and "NUL" in r.json()["message"]
    r = client.get("/api/v1/runs", params={"filter": "psi < 1"})
    assert r.status_code == 422
    for name in registry.METRIC_NAMES:
        assert name in r.json()["message"]
    r = client.get("/api/v1/runs", params={"filter": "controller in ('pdeso', 'PD') or "
                                                     "(kind = 'IMPACT' and hic15 < 1)"})
    assert r.status_code == 200 and r.json()["count"] == 0


@pytest.mark.parametrize("value", ["a\x00b", "\ud800", "é" * 300])
@pytest.mark.parametrize("field", ["rig_mode", "software_version", "tag"])
def test_hostile_strings_are_refused_or_match_nothing(db, field, value):
    """NUL (which PostgreSQL's text cannot hold) and lone surrogates are 422s, never a
    database error; a long string simply matches nothing."""
    factory, _ = db
    text = f"{field} = '{value}' or {field} in ('{value}', 'x')"
    with factory() as s:
        try:
            got, count, _ = list_runs(s, text, "id", 10, None)
        except Invalid as exc:
            assert exc.errors[0]["path"] == "filter" and "NUL" in exc.message
        else:
            assert count == 0 and got == []
