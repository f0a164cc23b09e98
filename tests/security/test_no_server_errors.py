"""Inputs that used to crash routes with a 500, each a class, against a real server: every one
now gets a 4xx whose JSON body names the field and says what to change. Also the bound on the
size of one /series answer (VSL_LAB_SERIES_MAX_VALUES_JSON)."""

from __future__ import annotations

import base64
import io
import json

import numpy as np
import pytest

from tests.security.conftest import raw_request
from tests.vsl_lab.conftest import ADMIN, ServerProcess, wait_item
from tests.vsl_lab.test_error_codes import documented

API = "/api/v1"
JSON_BOUND = 20_000


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    path = tmp_path_factory.mktemp("no5xx")
    server = ServerProcess(path / "lab.sqlite3", path / "server.log")
    server.env["VSL_LAB_SERIES_MAX_VALUES_JSON"] = str(JSON_BOUND)
    try:
        server.start()
        with server.client() as c:
            item = c.post(f"{API}/queue/items", json={"kind": "impact"})
            assert item.status_code == 201, item.text
            server.run_id = wait_item(c, item.json()["id"])["run_id"]
            c.post(f"{API}/queue/pause")
        yield server
    finally:
        server.stop()


def _is_4xx_naming(r, path: str | None = None) -> dict:
    assert 400 <= r.status_code < 500, (r.status_code, r.text[:300])
    body = r.json()
    assert body["message"] and isinstance(body["errors"], list)
    assert body["code"] in documented(), body
    if path is not None:
        assert path in [e["path"] for e in body["errors"]], body
    return body


def _get(srv, path: str, header: tuple[bytes, bytes] | None = None) -> tuple[int, dict]:
    head = f"GET {path} HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {ADMIN}\r\n".encode()
    if header:
        head += header[0] + b": " + header[1] + b"\r\n"
    status, body = raw_request(srv.port, head + b"Connection: close\r\n\r\n")
    return status, json.loads(body) if body.startswith(b"{") else {}


@pytest.mark.parametrize("value", [b"\xb2", b"\xc3\xa9", b"\xff" * 3, b"1" * 5000, b"9" * 20,
                                   b"-1", b"1e3", b"0x10", "١٢".encode(), b"4611686018427387905"])
def test_a_bad_last_event_id_is_a_422(srv, value):
    status, body = _get(srv, f"{API}/events?max_seconds=0.2", (b"Last-Event-ID", value))
    assert status == 422, (status, body)
    assert body["errors"][0]["path"] == "Last-Event-ID" and "omit it" in body["message"]


def test_a_good_last_event_id_still_resumes(srv):
    status, _ = _get(srv, f"{API}/events?max_seconds=0.2", (b"Last-Event-ID", b" 0 "))
    assert status == 200


@pytest.mark.parametrize("query", ["t_end=1e306", "t_start=1e306", "t_start=-1e306",
                                   "t_end=-1e306&t_start=-1e307", "t_start=5e-324",
                                   "t_start=-1.7976931348623157e308&t_end=1.7976931348623157e308",
                                   "t_end=1e-300&decimate=1000000"])
def test_extreme_series_ranges_are_clipped_to_the_run(srv, query):
    with srv.client() as c:
        r = c.get(f"{API}/runs/{srv.run_id}/series?channels=contact_force_n&{query}")
        assert r.status_code == 200, r.text[:300]
        run = c.get(f"{API}/runs/{srv.run_id}").json()
    assert len(r.json()["t_s"]) <= run["n_samples"]


def _cursor(obj: object) -> str:
    raw = obj if isinstance(obj, bytes) else json.dumps(obj).encode()
    return base64.urlsafe_b64encode(raw).decode()


@pytest.mark.parametrize(("sort", "cursor"), [
    ("hic15", _cursor({"v": [1, 2], "id": 3})),
    ("-hic15", _cursor({"v": {"a": 1}, "id": 3})),
    ("created_at", _cursor({"v": {"t": "0001-01-01T00:00:00+14:00"}, "id": 1})),
    ("-created_at", _cursor({"v": {"t": "9999-12-31T23:59:59-14:00"}, "id": 1})),
    ("created_at", _cursor({"v": 1.5, "id": 1})),
    ("kind", _cursor({"v": 7, "id": 1})),
    ("kind", _cursor(b'{"v": "\\ud800", "id": 1}')),
    ("id", _cursor(b'{"v": 1, "id": Infinity}')),
    ("hic15", _cursor(b'{"v": NaN, "id": 1}')),
    ("hic15", _cursor({"v": 1, "id": 1e300})),
    ("hic15", _cursor({"v": 1, "id": True})),
    ("hic15", _cursor([1, 2])),
    ("hic15", _cursor("text")),
    ("hic15", _cursor(b"[" * 180 + b"]" * 180)),
    ("hic15", "not base64 at all ü"),
])
def test_a_forged_cursor_is_a_422(srv, sort, cursor):
    with srv.client() as c:
        body = _is_4xx_naming(c.get(f"{API}/runs", params={"sort": sort, "cursor": cursor}),
                              "cursor")
    assert "start again without it" in body["message"]


@pytest.mark.parametrize("bad", ["created_at > '0001-01-01T00:00:00+14:00'",
                                 "started_at < '9999-12-31T23:59:59-14:00'",
                                 "finished_at >= '0001-01-01T05:00:00+05:01'"])
def test_times_that_leave_the_range_in_utc_are_a_422(srv, bad):
    with srv.client() as c:
        body = _is_4xx_naming(c.get(f"{API}/runs", params={"filter": bad}), "filter")
    assert "0001-01-02" in body["message"]


@pytest.mark.parametrize("fine", ["created_at > '0001-01-01T00:00:00-14:00'",
                                  "created_at < '9999-12-31T23:59:59+14:00'",
                                  "created_at > '0001-01-01'", "created_at < '9999-12-31'"])
def test_times_at_the_range_ends_that_stay_in_range_work(srv, fine):
    with srv.client() as c:
        assert c.get(f"{API}/runs", params={"filter": fine}).status_code == 200


SURROGATES = [
    ("PATCH", "runs/{run}", b'{"note": "\\ud800"}', "note"),
    ("PATCH", "runs/{run}", b'{"note": "ok \\udfff then"}', "note"),
    ("PATCH", "runs/{run}", b'{"tags": ["a", "\\uDBFF"]}', "tags.1"),
    ("POST", "tokens", b'{"name": "\\ud83d", "role": "viewer"}', "name"),
    ("POST", "queue/items", b'{"kind": "motion", "\\ud800": 1}', "body"),
    ("POST", "queue/batch", b'{"items": [{"kind": "impact"}, {"kind": "\\udc00"}]}',
     "items.1.kind"),
    ("PATCH", "runs/{run}", '{"note": "\ud800"}'.encode("utf-16-le", "surrogatepass"), "note"),
]


@pytest.mark.parametrize(("method", "path", "body", "where"), SURROGATES)
def test_text_with_lone_surrogates_is_a_422_naming_the_field(srv, method, path, body, where):
    with srv.client() as c:
        before = c.get(f"{API}/runs/{srv.run_id}").json()
        r = c.request(method, f"{API}/{path.format(run=srv.run_id)}", content=body,
                      headers={"Content-Type": "application/json"})
        body_ = _is_4xx_naming(r, where)
        assert "surrogate" in body_["message"]
        assert c.get(f"{API}/runs/{srv.run_id}").json() == before


def test_a_valid_surrogate_pair_is_ordinary_text(srv):
    with srv.client() as c:
        r = c.patch(f"{API}/runs/{srv.run_id}", content=b'{"note": "arm \\ud83e\\udd16"}',
                    headers={"Content-Type": "application/json"})
        assert r.status_code == 200 and r.json()["note"] == "arm \U0001F916"


def test_a_series_answer_is_bounded_and_says_how_to_ask(srv):
    with srv.client() as c:
        run = c.get(f"{API}/runs/{srv.run_id}").json()
        n, k = run["n_samples"], len(run["channels"])
        assert n * (k + 1) > JSON_BOUND  # the whole run does not fit one JSON answer
        body = _is_4xx_naming(c.get(f"{API}/runs/{srv.run_id}/series"), "decimate")
        assert "decimate=" in body["message"] and "t_start" in body["message"]
        assert "npz" in body["message"]
        need = int(body["message"].split("decimate=")[1].split()[0])
        ok = c.get(f"{API}/runs/{srv.run_id}/series", params={"decimate": need})
        assert ok.status_code == 200 and len(ok.json()["t_s"]) * (k + 1) <= JSON_BOUND
        assert c.get(f"{API}/runs/{srv.run_id}/series",
                     params={"decimate": need - 1}).status_code == 422
        npz = c.get(f"{API}/runs/{srv.run_id}/series", params={"format": "npz"})
        assert npz.status_code == 200  # the binary formats have their own, larger bound


def test_decimation_chunk_by_chunk_equals_decimating_the_whole(srv):
    with srv.client() as c:
        whole = np.load(io.BytesIO(c.get(
            f"{API}/runs/{srv.run_id}/series", params={"format": "npz"}).content))
        for start, step in ((None, 7), (0.01, 13), (-0.05, 1000)):
            params = {"format": "npz", "decimate": step, **({"t_start": start} if start
                                                                is not None else {})}
            part = np.load(io.BytesIO(c.get(
                f"{API}/runs/{srv.run_id}/series", params=params).content))
            i0 = int(np.searchsorted(whole["t_s"], part["t_s"][0] - 1e-12)) if len(
                part["t_s"]) else 0
            for name in whole.files:
                np.testing.assert_array_equal(part[name], whole[name][i0::step])
