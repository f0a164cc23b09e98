"""Generated hostile requests against every route of the OpenAPI schema: no 5xx, ever, and
every error answer is ``{"code", "message", "errors": [...]}`` with a documented code.

Where schemathesis (``test_fuzz_schemathesis.py``) draws inputs that fit the schema, this draws
the classes that broke routes before: header values of arbitrary latin-1 bytes and huge digit
strings, query values that are huge, tiny or non-finite floats, repeated (lists) or JSON of the
wrong type, cursors that are base64 of arbitrary JSON, times at the ends of the datetime range
with offsets, filter expressions over every field, and JSON bodies with lone surrogates, huge
numbers and wrong types in every field of the route's own schema.

Bounded in ``make test`` (``VSL_FUZZ_GENERATED`` examples per route, 60 by default); the
``slow`` variant draws 300 per route.
"""

from __future__ import annotations

import base64
import json
import os
import string
from collections.abc import Iterator
from typing import Any
from urllib.parse import quote

import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.vsl_lab.conftest import ADMIN, auth, wait_item
from tests.vsl_lab.test_error_codes import documented
from vsl_lab import filters
from vsl_lab.api.app import create_app
from vsl_lab.settings import Settings

API = "/api/v1"
CODES = documented()
EXAMPLES = int(os.environ.get("VSL_FUZZ_GENERATED", "60"))


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Iterator[dict[str, Any]]:
    """A real app (lifespan, worker, SQLite file) with one finished run of each kind."""
    path = tmp_path_factory.mktemp("fuzzgen") / "lab.sqlite3"
    app = create_app(Settings(database_url=f"sqlite:///{path}", viewer_enabled=False,
                              bootstrap_token=ADMIN, signin_failures_per_minute=1_000_000,
                              event_stream_max_s=1.0))
    with TestClient(app, raise_server_exceptions=False) as c:
        c.headers.update(auth(ADMIN))
        ids = [c.post(f"{API}/queue/items", json=spec).json()["id"]
               for spec in ({"kind": "impact"}, {"kind": "motion", "target_angle_rad": 0.2})]
        runs = [wait_item(c, i)["run_id"] for i in ids]
        c.post(f"{API}/queue/pause")
        yield {"client": c, "schema": app.openapi(), "runs": runs, "items": ids}


# -- values ------------------------------------------------------------------------------

FLOATS = st.one_of(
    st.sampled_from(["1e306", "-1e306", "1e300", "1e308", "1.8e308", "1e-320", "5e-324", "-0",
                     "nan", "inf", "-Infinity", "1e999", "0x10", "1_000", "١٢"]),
    st.floats(1e300, 1.7976931348623157e308).map(repr),  # overflows once scaled by a rate
    st.floats(-1.7976931348623157e308, -1e300).map(repr),
    st.floats(-1e-300, 1e-300).map(repr),
    st.floats(allow_nan=True, allow_infinity=True).map(repr))
DIGITS = st.one_of(st.integers(1, 30), st.integers(4000, 6000)).map(lambda n: "9" * n)
INTS = st.integers(-(2**70), 2**70).map(str)
RANGE_END_TIMES = st.builds(
    lambda date, clock, off: f"{date}T{clock}{off}",
    st.sampled_from(["0001-01-01", "9999-12-31", "0001-01-02", "9999-12-30", "2026-12-01"]),
    st.sampled_from(["00:00:00", "23:59:59", "23:59:59.999999", "12:00"]),
    st.sampled_from(["+14:00", "-14:00", "+23:59", "-23:59:59", "Z", "", "+00:00"]))
JSON_LEAF = st.one_of(st.none(), st.booleans(), st.integers(-(2**80), 2**80),
                      st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=8),
                      st.sampled_from([1e308, -1e308, 5e-324, 2**63, -(2**63) - 1]))
JSON_ANY = st.recursive(JSON_LEAF, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8)
CURSORS = st.one_of(
    st.builds(lambda v, i: base64.urlsafe_b64encode(json.dumps({"v": v, "id": i}).encode())
              .decode(), st.one_of(st.lists(JSON_LEAF, max_size=3),
                                   RANGE_END_TIMES.map(lambda t: {"t": t}), JSON_ANY),
              st.one_of(st.integers(1, 3), JSON_LEAF)),
    JSON_ANY.map(lambda v: base64.urlsafe_b64encode(json.dumps(v).encode()).decode()),
    st.text(max_size=40))
VALUES_BY_KIND = {
    "time": RANGE_END_TIMES.map(lambda t: f"'{t}'"),
    "number": st.one_of(FLOATS, INTS, DIGITS.map(lambda d: d[:1500])),
    "text": st.text(max_size=10).map(lambda t: "'" + t.replace("'", "''") + "'")}


@st.composite
def _condition(draw: st.DrawFn) -> str:
    kind = draw(st.sampled_from(["time", "number", "text", "any"]))
    fields = {"time": filters.TIME, "number": filters.NUMERIC, "text": (*filters.TEXT, "tag"),
              "any": (*filters.FIELDS, "tag", "nope")}[kind]
    value = st.one_of(*VALUES_BY_KIND.values(), st.just("null")) if kind == "any" else \
        VALUES_BY_KIND[kind]
    op = draw(st.sampled_from(["=", "!=", "<", "<=", ">", ">=", "~"]))
    return f"{draw(st.sampled_from(fields))} {op} {draw(value)}"


@st.composite
def _membership(draw: st.DrawFn) -> str:
    field = draw(st.sampled_from([*filters.FIELDS, "tag", "nope"]))
    values = draw(st.lists(st.one_of(*VALUES_BY_KIND.values(), st.just("null")), min_size=0,
                           max_size=3))
    negate = draw(st.sampled_from(["", "not ", "NOT "]))
    return f"{field} {negate}in ({', '.join(values)})"


def _grouped(parts: list[str], joiners: list[str], opens: list[bool]) -> str:
    """Conditions joined by and/or, some opened by '(' (closed at the end, or not at all)."""
    out, depth = [], 0
    for part, joiner, opened in zip(parts, joiners, opens, strict=False):
        if opened:
            out.append("(")
            depth += 1
        out.extend([part, joiner])
    text = " ".join(out[:-1]) if out else ""
    return text + ")" * (depth if joiners[-1] != "and" else max(0, depth - 1))


FILTERS = st.builds(_grouped,
                    st.lists(st.one_of(_condition(), _membership()), min_size=1, max_size=4),
                    st.lists(st.sampled_from(["and", "or", "OR", "And"]), min_size=4, max_size=4),
                    st.lists(st.booleans(), min_size=4, max_size=4))
SCALARS = st.one_of(FLOATS, DIGITS, INTS, RANGE_END_TIMES, CURSORS, FILTERS,
                    JSON_ANY.map(json.dumps), st.text(max_size=20))
QUERY_VALUES = st.one_of(SCALARS, st.lists(SCALARS, min_size=2, max_size=3))
HEADER_BYTES = st.one_of(
    st.sampled_from([b"1" * 5000, b"\xb2", "٣".encode(), b"9" * 25, b"\xb9", b"-1"]),
    st.binary(max_size=40).map(lambda b: b.replace(b"\r", b"").replace(b"\n", b"")),
    st.text(st.characters(codec="latin-1"), max_size=40).map(lambda s: s.encode("latin-1")
                                                               .replace(b"\r", b"")
                                                               .replace(b"\n", b"")),
    DIGITS.map(str.encode), INTS.map(str.encode), FLOATS.map(str.encode))
LONE_SURROGATES = st.text(st.characters(categories=["Cs"]), min_size=1, max_size=3)
NASTY_JSON = st.one_of(LONE_SURROGATES, st.lists(LONE_SURROGATES, min_size=1, max_size=2),
                       JSON_ANY, st.builds(lambda a, s: a + s,
                                                              st.text(max_size=5),
                                                              LONE_SURROGATES),
                       st.sampled_from([1e308, -1e308, 5e-324, 2**64, -(2**64)]),
                       RANGE_END_TIMES)


def _fields(schema: dict[str, Any], node: Any, seen: set[str] | None = None) -> set[str]:
    """Every property name reachable from ``node`` in the OpenAPI document."""
    seen = set() if seen is None else seen
    names: set[str] = set()
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str) and ref not in seen:
            seen.add(ref)
            target: Any = schema
            for part in ref.lstrip("#/").split("/"):
                target = target[part]
            names |= _fields(schema, target, seen)
        names |= set(node.get("properties", {}))
        for value in node.values():
            names |= _fields(schema, value, seen)
    elif isinstance(node, list):
        for value in node:
            names |= _fields(schema, value, seen)
    return names


SEEDS = {"/queue/items": {"kind": "motion"}, "/queue/batch": {"items": [{"kind": "impact"}]},
         "/move": {"position": 1}, "/runs/{run_id}": {"tags": ["a"], "note": "n"},
         "/tokens": {"name": "fuzz", "role": "viewer"}, "/plan": {"kind": "motion"}}


def _bodies(path: str, names: list[str]) -> st.SearchStrategy[bytes]:
    seed = next((v for k, v in SEEDS.items() if path.endswith(k)), {})
    keys = st.sampled_from(names or ["x"])
    mutated = st.builds(lambda extra: {**seed, **extra},
                        st.dictionaries(keys, NASTY_JSON, min_size=1, max_size=3))
    in_items = st.builds(lambda extra: {"items": [{"kind": "impact"}, {"kind": "motion",
                                                                       **extra}]},
                         st.dictionaries(keys, NASTY_JSON, min_size=1, max_size=2))
    as_json = st.one_of(mutated, mutated, in_items, NASTY_JSON).map(
        lambda v: json.dumps(v, ensure_ascii=True).encode())
    return st.one_of(as_json, as_json, as_json.map(lambda b: b.decode().encode("utf-16")),
                     st.binary(max_size=60), st.just(b""))


def _operations() -> list[tuple[str, str]]:
    app = create_app(Settings(database_url="sqlite:///:memory:", viewer_enabled=False))
    return [(method.upper(), path) for path, ops in app.openapi()["paths"].items()
            for method in ops]


OPERATIONS = _operations()
ID_VALUES = st.one_of(st.integers(-3, 4).map(str), st.sampled_from(
    [str(2**62), str(2**63), str(2**64), "1e3", "0x1", "-0", "١", "%00", "..%2f"]), DIGITS)


SORTS = st.sampled_from([f"{sign}{f}" for f in filters.FIELDS for sign in ("", "-")])


def _hostile(name: str, schema: dict[str, Any]) -> st.SearchStrategy[Any]:
    """Hostile values for one parameter, weighted to the classes its type invites."""
    kinds = {t.get("type") for t in schema.get("anyOf", [schema])}
    if name == "cursor":
        own: st.SearchStrategy[Any] = CURSORS
    elif name == "filter":
        own = FILTERS
    elif "number" in kinds:
        own = FLOATS
    elif "integer" in kinds:
        own = st.one_of(INTS, DIGITS, FLOATS)
    else:
        own = SCALARS
    return st.one_of(own, own, QUERY_VALUES)


def _plausible(name: str, schema: dict[str, Any]) -> st.SearchStrategy[Any]:
    """Values a careful client would send (so that the hostile one reaches deep code)."""
    options = [t for t in schema.get("anyOf", [schema]) if t.get("type") != "null"]
    first = options[0] if options else {}
    if "enum" in first:
        return st.sampled_from(first["enum"])
    named = {"sort": SORTS, "channels": st.sampled_from(["contact_force_n", "q1_rad",
                                                         "torque_nm"]),
             "filter": st.sampled_from(["", "kind = 'impact'", "hic15 >= 0"]),
             "ids": st.just("1,2")}
    if name in named:
        return named[name]
    if first.get("type") == "number":
        return st.floats(-1.0, 10.0)
    if first.get("type") == "integer":
        low = max(1, int(first.get("minimum", 1)))
        return st.integers(low, max(low, 5))
    return st.just(schema["default"]) if "default" in schema else st.text(string.ascii_letters,
                                                                          max_size=5)


@st.composite
def requests(draw: st.DrawFn, lab: dict[str, Any], method: str, path: str) -> dict[str, Any]:
    """One request whose chosen part(s) (a parameter, a header, the body, the path) are
    hostile and whose other parts are plausible or absent."""
    op = lab["schema"]["paths"][path][method.lower()]
    params = [p for p in op.get("parameters", []) if p["in"] in ("path", "query")]
    has_body = "requestBody" in op
    targets = [p["name"] for p in params] + ["Last-Event-ID", "headers"] + (
        ["body"] if has_body else [])
    attacked = set(draw(st.lists(st.sampled_from(targets), min_size=1, max_size=2)))
    url, query = path, {}
    for p in params:
        schema = p.get("schema", {})
        if p["in"] == "path":
            known = str(draw(st.sampled_from(lab["runs"] + lab["items"])))
            value = draw(ID_VALUES) if p["name"] in attacked else known
            if path.startswith("/api/v1/tokens/") and value.strip("0") in ("1", ""):
                value = "2"  # keep the fuzzing admin's own token
            url = url.replace("{" + p["name"] + "}", quote(value, safe=string.digits + "%"))
        elif p["name"] in attacked:
            query[p["name"]] = draw(_hostile(p["name"], schema))
        elif draw(st.booleans()):
            query[p["name"]] = draw(_plausible(p["name"], schema))
    if path.endswith("/events") and "max_seconds" not in attacked:
        query["max_seconds"] = "0.05"  # it must end (the server also caps its lifetime)
    headers: dict[str, bytes] = {"Authorization": f"Bearer {ADMIN}".encode()}
    if "Last-Event-ID" in attacked:
        headers["Last-Event-ID"] = draw(HEADER_BYTES)
        query.pop("since", None)  # which would take precedence
    if "headers" in attacked:
        for name in ("Authorization", "Content-Type", "X-Forwarded-For", "Accept", "Forwarded"):
            if draw(st.booleans()):
                raw = draw(HEADER_BYTES)
                headers[name] = b"Bearer " + raw if name == "Authorization" else raw
    body = None
    if has_body or "headers" in attacked:
        names = sorted(_fields(lab["schema"], op.get("requestBody", {})))
        seed = next((v for k, v in SEEDS.items() if path.endswith(k)), {})
        body = draw(_bodies(path, names)) if "body" in attacked or not has_body else \
            json.dumps(seed).encode()
        headers.setdefault("Content-Type", b"application/json")
    return {"method": method, "url": url, "params": query, "headers": headers, "content": body}


def _check(lab: dict[str, Any], req: dict[str, Any]) -> None:
    c: TestClient = lab["client"]
    r = c.request(req["method"], req["url"], params=req["params"], headers=req["headers"],
                  content=req["content"])
    assert r.status_code < 500, (req, r.status_code, r.text[:500])
    if r.status_code >= 400 and r.headers.get("content-type", "").startswith("application/json"):
        body = r.json()
        assert body.get("code") in CODES, (req, body)
        assert isinstance(body.get("message"), str) and body["message"], (req, body)
        assert isinstance(body.get("errors"), list), (req, body)
        for err in body["errors"]:
            assert set(err) >= {"path", "message"}, (req, body)
    if req["url"].endswith(("/queue/resume", "/rig/reset")):  # run nothing while fuzzing
        c.post(f"{API}/queue/pause")
        c.post(f"{API}/queue/clear")
        c.post(f"{API}/queue/abort")


def _run(lab: dict[str, Any], method: str, path: str, examples: int) -> None:
    @settings(max_examples=examples, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(req=requests(lab, method, path))
    def fuzz(req: dict[str, Any]) -> None:
        _check(lab, req)

    fuzz()


@pytest.mark.parametrize(("method", "path"), OPERATIONS)
def test_no_5xx_from_generated_hostile_requests(lab, method, path):
    _run(lab, method, path, EXAMPLES)


@pytest.mark.slow
@pytest.mark.parametrize(("method", "path"), OPERATIONS)
def test_no_5xx_from_generated_hostile_requests_long(lab, method, path):
    _run(lab, method, path, 300)
