"""The filter language and cursor paging against a Python evaluation of the same rows."""

from __future__ import annotations

import random

import pytest
from sqlalchemy import select

from vsl_lab.db.engine import make_engine, make_sessionmaker
from vsl_lab.db.migrate import upgrade
from vsl_lab.db.models import Run
from vsl_lab.errors import Invalid
from vsl_lab.filters import ENUMS, FIELDS, NUMERIC
from vsl_lab.services.runs import list_runs

OPS = ["=", "!=", "<", "<=", ">", ">="]
CHOICES = {"kind": ["motion", "impact"], "status": ["completed", "aborted", "failed"],
           "controller": ["PD", "PDESO", "PDESODF"], "covering": ["rigid", "foam", None],
           "link_mode": ["VSL", "CSL", None], "stiffness_mode": ["scheduled", "constant"]}
NUMS = ["hic15", "peak_force_n", "tip_deflection_rms_mm", "impact_speed_m_s", "seed"]


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def db(tmp_path_factory, request):
    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path_factory.mktemp('f') / 'f.sqlite3'}"
    else:  # the session's throwaway server (tests/vsl_lab/pg.py), TimeZone Asia/Kathmandu
        pg = request.getfixturevalue("postgres")
        url = pg.url(pg.create_database())
    upgrade(url)
    factory = make_sessionmaker(make_engine(url))
    rng = random.Random(7)
    rows = []
    with factory.begin() as s:
        for _ in range(300):
            values = {k: rng.choice(v) for k, v in CHOICES.items()}
            for name in NUMS:
                values[name] = None if rng.random() < 0.2 else round(rng.uniform(0, 10), 1)
            values["seed"] = None if values["seed"] is None else int(values["seed"])
            run = Run(spec={}, rig_mode="sim", software_version="t", channels=[],
                      sample_rate_hz=1.0, **values)
            s.add(run)
            rows.append(run)
        s.flush()
        snapshot = [{"id": r.id, **{k: getattr(r, k) for k in [*CHOICES, *NUMS]}} for r in rows]
    return factory, snapshot


def _py(row, field, op, value):
    x = row[field]
    if value is None:
        return (x is None) if op == "=" else (x is not None)
    if x is None:
        return False  # SQL: comparisons with NULL are not true
    return {"=": x == value, "!=": x != value, "<": x < value, "<=": x <= value,
            ">": x > value, ">=": x >= value}[op]


def _literal(value):
    if value is None:
        return "null"
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    return repr(value)


def test_random_filters_match_python(db):
    factory, rows = db
    rng = random.Random(11)
    for _ in range(300):
        conds = []
        for _ in range(rng.randint(1, 3)):
            field = rng.choice([*CHOICES, *NUMS])
            if field in CHOICES:
                op = rng.choice(["=", "!="])
                value = rng.choice(CHOICES[field])
            else:
                op = rng.choice(OPS)
                value = rng.choice([round(rng.uniform(0, 10), 1), None])
                if value is None:
                    op = rng.choice(["=", "!="])
            conds.append((field, op, value))
        text = " and ".join(f"{f} {o} {_literal(v)}" for f, o, v in conds)
        if rng.random() < 0.5:
            text = text.replace(" and ", " AND ")
        expected = sorted(r["id"] for r in rows
                          if all(_py(r, f, o, v) for f, o, v in conds))
        with factory() as s:
            got, count, _ = list_runs(s, text, "id", 1000, None)
        assert sorted(r.id for r in got) == expected, text
        assert count == len(expected)


@pytest.mark.parametrize("sort", ["hic15", "-hic15", "covering", "-peak_force_n", "id", "-id",
                                  "seed"])
def test_cursor_pages_cover_everything_once_in_a_stable_order(db, sort):
    factory, rows = db
    name, desc = sort.lstrip("-"), sort.startswith("-")
    # SQLite's order: NULL is the smallest value (first ascending, last descending)
    present = [r["id"] for r in sorted((r for r in rows if r[name] is not None),
                                       key=lambda r: (r[name], r["id"]), reverse=desc)]
    nulls = [r["id"] for r in sorted((r for r in rows if r[name] is None),
                                     key=lambda r: r["id"], reverse=desc)]
    expected = present + nulls if desc else nulls + present
    got, cursor = [], None
    with factory() as s:
        while True:
            page, count, cursor = list_runs(s, "", sort, 37, cursor)
            got += [r.id for r in page]
            assert count == len(rows)
            if cursor is None:
                break
    assert got == expected


@pytest.mark.parametrize(
    "text",
    [
        "hic15 < 1; DROP TABLE runs",
        "kind = 'x' or 1=1",
        "kind = 'motion' and",
        "nonsense = 1",
        "hic15 <",
        "hic15 < 'ten'",
        "kind = motion",
        "kind < null",
        "hic15 == 3",
        "kind = 'a'' OR ''1''=''1'",  # a quoted value, treated as a value
        "(kind = 'motion'",
        "kind = 'motion')",
        "kind in ()",
        "kind in ('motion', null)",
        "kind = 'a'' or ''1''=''1' or kind < 'x'",
        "tag > 'x'",
        "created_at > 'yesterday'",
    ],
)
def test_injection_and_bad_syntax(db, text):
    factory, rows = db
    with factory() as s:
        try:
            got, count, _ = list_runs(s, text, "id", 1000, None)
        except Invalid as exc:
            assert exc.errors[0]["path"] == "filter"
            assert exc.message
        else:  # only a harmless value comparison may pass
            assert count == 0 and got == []
        assert len(list(s.scalars(select(Run.id)))) == len(rows)  # nothing was executed


def test_every_field_is_accepted(db):
    factory, _ = db
    with factory() as s:
        for name in FIELDS:
            value = "1" if name in NUMERIC else ("'2026-01-01'" if name.endswith("_at") else
                                                 f"'{ENUMS[name][0]}'" if name in ENUMS
                                                 else "'x'")
            rows, count, cursor = list_runs(s, f"{name} != {value}", name, 5, None)
            assert len(rows) == min(5, count)
            assert (cursor is None) == (count <= 5)


def test_bad_sort_limit_and_cursor(db):
    factory, _ = db
    with factory() as s:
        for kwargs, path in (({"sort": "colour"}, "sort"), ({"limit": 0}, "limit"),
                             ({"cursor": "garbage!"}, "cursor")):
            args = {"filter_text": "", "sort": "id", "limit": 10, "cursor": None, **kwargs}
            with pytest.raises(Invalid) as exc:
                list_runs(s, **args)
            assert exc.value.errors[0]["path"] == path
