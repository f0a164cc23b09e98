"""Every error answer carries a stable ``code`` (issue 20, item 7).

Representative failing requests of each status, against the in-process app (and, for the
Python client, a real server process): each answer is ``{"code", "message", "errors"}`` with the
code a client would match on, and that code is in ``docs/api.md``'s table. The table, the
``ErrorCode`` enum, the OpenAPI schema and the codes the code base raises (read from its source)
are one list, each code with one status.
"""

from __future__ import annotations

import ast
import functools
import re
import threading
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from tests.vsl_lab.conftest import (
    ADMIN,
    RIG_SECRET,
    ROOT,
    ServerProcess,
    auth,
    free_port,
    make_token,
)
from vsl_lab import errors
from vsl_lab.api.app import create_app
from vsl_lab.client import LabClient, LabError
from vsl_lab.errors import ErrorCode
from vsl_lab.schemas import ErrorBody
from vsl_lab.services.auth import Principal, authenticate
from vsl_lab.settings import Settings

API = "/api/v1"
DOC = ROOT / "docs" / "api.md"
BACKEND = ROOT / "backend"
ROW = re.compile(r"^\| `([a-z_]+)` \| (\d{3}) \|", re.MULTILINE)

PENDING: dict[ErrorCode, str] = {}
"""Codes declared and documented whose raise sits in a file outside this change's scope."""


def documented() -> dict[str, int]:
    """``docs/api.md``'s table: code → status."""
    rows = ROW.findall(DOC.read_text())
    table = {code: int(status) for code, status in rows}
    assert len(table) == len(rows), "a code is listed twice in docs/api.md"
    return table


def _error_body(r: httpx.Response, status: int, code: ErrorCode) -> dict[str, Any]:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/json"), r.headers
    body = r.json()
    assert set(body) == {"code", "message", "errors"}, body
    assert body["code"] == code, body
    assert documented()[body["code"]] == status, body
    assert body["message"], body
    ErrorBody.model_validate(body)  # the schema the OpenAPI document declares
    return body


# --- each status, in process ------------------------------------------------------------

def test_an_unknown_run_is_not_found(client: TestClient) -> None:
    body = _error_body(client.get(f"{API}/runs/987654"), 404, ErrorCode.NOT_FOUND)
    assert "987654" in body["message"]


def test_an_unknown_path_is_not_found(client: TestClient) -> None:
    _error_body(client.get(f"{API}/no-such-thing"), 404, ErrorCode.NOT_FOUND)


def test_a_wrong_method_is_method_not_allowed(client: TestClient) -> None:
    r = client.delete(f"{API}/health")
    _error_body(r, 405, ErrorCode.METHOD_NOT_ALLOWED)
    assert "GET" in r.headers["allow"]


def test_an_action_the_state_does_not_allow_is_a_conflict(client: TestClient) -> None:
    _error_body(client.post(f"{API}/queue/abort"), 409, ErrorCode.CONFLICT)  # nothing runs


def test_a_field_of_the_wrong_type_is_invalid(client: TestClient) -> None:
    body = _error_body(client.post(f"{API}/queue/items",
                                   json={"kind": "motion", "v_max_rad_s": "fast"}),
                       422, ErrorCode.INVALID)
    assert body["errors"][0]["path"] == "v_max_rad_s"


def test_a_bad_query_checked_by_a_service_is_invalid(client: TestClient) -> None:
    body = _error_body(client.get(f"{API}/runs", params={"sort": "nope"}),
                       422, ErrorCode.INVALID)
    assert body["errors"][0]["path"] == "sort"


def test_a_body_that_is_not_json_is_invalid(client: TestClient) -> None:
    _error_body(client.post(f"{API}/queue/items", content=b'{"kind": ',
                            headers={"Content-Type": "application/json"}),
                422, ErrorCode.INVALID)


def test_a_lone_surrogate_refused_by_the_body_limit_is_invalid(client: TestClient) -> None:
    _error_body(client.post(f"{API}/queue/items", content=b'{"kind": "motion", "note": '
                            b'"\\ud800"}', headers={"Content-Type": "application/json"}),
                422, ErrorCode.INVALID)


@pytest.mark.safety
def test_a_spec_the_interlock_refuses_is_interlock_refused(client: TestClient) -> None:
    # VC at 1.04 rad/s overshoots the HIC-derived limit: refused by the interlock's simulation
    r = client.post(f"{API}/queue/items", json={"kind": "motion", "v_max_rad_s": 1.04})
    assert r.status_code == 422 and "lower v_max_rad_s" in r.json()["message"], r.text
    _error_body(r, 422, ErrorCode.INTERLOCK_REFUSED)


def test_no_token_is_unauthorized(client: TestClient) -> None:
    r = client.get(f"{API}/runs", headers={"Authorization": ""})
    _error_body(r, 401, ErrorCode.UNAUTHORIZED)
    assert r.headers["www-authenticate"] == "Bearer"
    _error_body(client.get(f"{API}/runs", headers=auth("vsl_no_such_token_0123456789")),
                401, ErrorCode.UNAUTHORIZED)


def test_a_viewer_posting_is_forbidden(client: TestClient) -> None:
    viewer = make_token(client, "viewer")
    _error_body(client.post(f"{API}/queue/items", json={"kind": "impact"},
                            headers=auth(viewer)), 403, ErrorCode.FORBIDDEN)


def test_a_huge_body_is_too_large(client: TestClient, settings: Settings) -> None:
    body = _error_body(client.post(f"{API}/queue/items",
                                   content=b" " * (settings.max_request_bytes + 1),
                                   headers={"Content-Type": "application/json"}),
                       413, ErrorCode.TOO_LARGE)
    assert body["errors"][0]["path"] == "body"


@pytest.fixture
def app_with(settings: Settings) -> Iterator[Callable[..., TestClient]]:
    """``app_with(setting=value, …)``: an in-process app (admin's token sent) on the test's
    database with those settings changed; closed after the test."""
    opened: list[TestClient] = []

    def open_app(**changes: Any) -> TestClient:
        c = TestClient(create_app(Settings(**{**settings.model_dump(), **changes})))
        opened.append(c)
        c.__enter__()
        c.headers.update(auth(ADMIN))
        return c

    yield open_app
    for c in opened:
        c.__exit__(None, None, None)


def _admin(c: TestClient) -> Principal:
    return authenticate(c.app.state.lab.factory, f"Bearer {ADMIN}")  # type: ignore[attr-defined]


def test_failed_sign_ins_past_the_limit_are_too_many_requests(app_with) -> None:
    c = app_with(signin_failures_per_minute=1)
    wrong = auth("vsl_wrong_token_0123456789")
    _error_body(c.get(f"{API}/runs", headers=wrong), 401, ErrorCode.UNAUTHORIZED)
    _error_body(c.get(f"{API}/runs", headers=wrong), 429, ErrorCode.TOO_MANY_REQUESTS)


def test_a_token_past_its_budget_is_budget_exceeded(app_with) -> None:
    c = app_with(expensive_requests_per_token=1)
    release = c.app.state.budget.acquire(_admin(c))
    try:  # the admin's one expensive request is in progress: a list is one more
        r = c.get(f"{API}/runs")
        _error_body(r, 429, ErrorCode.BUDGET_EXCEEDED)
        assert int(r.headers["retry-after"]) >= 1
    finally:
        release()
    assert c.get(f"{API}/runs").status_code == 200


def test_every_stream_slot_taken_is_unavailable(app_with) -> None:
    c = app_with(max_event_streams=1, event_streams_reserved=0)
    release = c.app.state.streams.acquire(_admin(c))
    try:
        r = c.get(f"{API}/events")
        _error_body(r, 503, ErrorCode.UNAVAILABLE)
        assert int(r.headers["retry-after"]) >= 1
    finally:
        release()


@pytest.mark.safety
def test_an_estop_the_rig_does_not_confirm_is_rig_unconfirmed(app_with) -> None:
    """A program must tell 'use the hardware stop' from 'retry later' without reading text."""
    c = app_with(rig=f"bridge://127.0.0.1:{free_port()}", rig_secret=RIG_SECRET)
    body = _error_body(c.post(f"{API}/rig/estop"), 503, ErrorCode.RIG_UNCONFIRMED)
    assert "hardware stop" in body["message"].lower()


# --- the Python client ------------------------------------------------------------------

@pytest.fixture(scope="module")
def bridged_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A real server whose bridged rig is not there (so that no e-stop is confirmed)."""
    path = tmp_path_factory.mktemp("codes")
    srv = ServerProcess(path / "lab.sqlite3", path / "server.log")
    srv.env["VSL_LAB_RIG"] = f"bridge://127.0.0.1:{free_port()}"
    srv.start()
    yield srv
    srv.stop()


def _raised(call: Callable[[], object]) -> LabError:
    with pytest.raises(LabError) as caught:
        call()
    return caught.value


def test_the_client_raises_with_the_answers_code(bridged_server: ServerProcess) -> None:
    with LabClient(bridged_server.url, ADMIN) as lab:
        exc = _raised(lambda: lab.run(987654))
        assert (exc.status, exc.code) == (404, ErrorCode.NOT_FOUND) and "987654" in exc.message
        exc = _raised(lambda: lab.submit({"kind": "motion", "v_max_rad_s": "fast"}))
        assert (exc.status, exc.code) == (422, ErrorCode.INVALID)
        assert exc.errors[0]["path"] == "v_max_rad_s"
        viewer = lab._call("POST", "/tokens", json={"name": "v", "role": "viewer"}).json()
        exc = _raised(lab.estop)
        assert (exc.status, exc.code) == (503, ErrorCode.RIG_UNCONFIRMED)
    with LabClient(bridged_server.url, viewer["token"]) as lab:
        exc = _raised(lambda: lab.submit({"kind": "impact"}))
        assert (exc.status, exc.code) == (403, ErrorCode.FORBIDDEN)
    with LabClient(bridged_server.url, "vsl_no_such_token_0123456789") as lab:
        assert _raised(lab.queue).code == ErrorCode.UNAUTHORIZED


class _Proxy(BaseHTTPRequestHandler):
    """A proxy in front of the server that answers every request with a plain-text error."""

    def do_GET(self) -> None:
        status = int(self.path.rsplit("/", 1)[-1])
        text = b"upstream said no"
        self.send_response(status)
        self.send_header("Content-Type", "text/plain")
        self.send_header("Content-Length", str(len(text)))
        self.end_headers()
        self.wfile.write(text)

    def log_message(self, *args: object) -> None:
        pass


@pytest.mark.parametrize("status, code", [(404, ErrorCode.NOT_FOUND),
                                          (418, ErrorCode.BAD_REQUEST),
                                          (502, ErrorCode.INTERNAL),
                                          (503, ErrorCode.UNAVAILABLE)])
def test_an_answer_without_a_code_gets_its_statuss_code(status: int, code: ErrorCode) -> None:
    proxy = ThreadingHTTPServer(("127.0.0.1", 0), _Proxy)
    thread = threading.Thread(target=proxy.serve_forever, daemon=True)
    thread.start()
    try:
        with LabClient(f"http://127.0.0.1:{proxy.server_address[1]}", ADMIN) as lab:
            exc = _raised(lambda: lab.run(status))
        assert (exc.status, exc.code, exc.message) == (status, code, "upstream said no")
        assert documented()[exc.code] == status or code in (ErrorCode.BAD_REQUEST,
                                                            ErrorCode.INTERNAL)
    finally:
        proxy.shutdown()
        proxy.server_close()
        thread.join(10)


# --- one list: docs/api.md, ErrorCode, OpenAPI and the source ------------------------------

@functools.cache
def _trees() -> dict[Path, ast.Module]:
    """The backend's source files, parsed."""
    return {p: ast.parse(p.read_text(), str(p)) for p in sorted(BACKEND.rglob("*.py"))}


@functools.cache
def _uses() -> list[tuple[str, int, str, int | None]]:
    """Every ``ErrorCode.X`` in the backend's source outside the enum itself, as (file, line,
    code, the status it is answered with if the source says: the int beside it in the same
    call or dict entry, or the ``status`` of the class it is raised as or declared on)."""
    classes: dict[str, tuple[list[str], int | None]] = {}
    trees = _trees()
    for tree in trees.values():
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                status = next((s.value.value for s in node.body if isinstance(s, ast.Assign)
                               and [ast.unparse(t) for t in s.targets] == ["status"]
                               and isinstance(s.value, ast.Constant)
                               and isinstance(s.value.value, int)), None)
                classes[node.name] = ([ast.unparse(b) for b in node.bases], status)

    def status_of(name: str) -> int | None:
        while name in classes:
            bases, status = classes[name]
            if status is not None:
                return status
            name = bases[0] if bases else ""
        return None

    def code_of(node: ast.AST) -> str | None:
        if isinstance(node, ast.Attribute) and ast.unparse(node.value) == "ErrorCode":
            return str(getattr(ErrorCode, node.attr).value)
        return None

    found = []
    for path, tree in trees.items():
        where = str(path.relative_to(ROOT))
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and node.name != "ErrorCode":
                for s in node.body:
                    if isinstance(s, ast.Assign) and (code := code_of(s.value)):
                        found.append((where, s.lineno, code, status_of(node.name)))
            elif isinstance(node, ast.Call):
                values = [*node.args, *(k.value for k in node.keywords)]
                ints = [v.value for v in node.args if isinstance(v, ast.Constant)
                        and type(v.value) is int]
                status = ints[0] if ints else status_of(ast.unparse(node.func))
                found += [(where, node.lineno, c, status) for v in values if (c := code_of(v))]
            elif isinstance(node, ast.Dict):
                found += [(where, node.lineno, c, k.value if isinstance(k, ast.Constant)
                           and isinstance(k.value, int) else None)
                          for k, v in zip(node.keys, node.values, strict=True)
                          if k is not None and (c := code_of(v))]
    return found


def test_the_table_is_the_enum_and_each_code_has_one_status() -> None:
    assert sorted(documented()) == sorted(c.value for c in ErrorCode)
    for status, code in errors._BY_STATUS.items():
        assert documented()[code] == status, code


def test_every_code_the_source_answers_is_documented_with_its_status() -> None:
    uses = _uses()
    assert len(uses) > 20  # the walk found the raises
    table = documented()
    for where, line, code, status in uses:
        assert code in table, f"{where}:{line}: {code} is not in docs/api.md"
        assert status is None or table[code] == status, \
            f"{where}:{line}: {code} answered with {status}, docs/api.md says {table[code]}"


@pytest.mark.parametrize("code", [pytest.param(c, marks=pytest.mark.xfail(
    strict=True, reason=PENDING[c])) if c in PENDING else c for c in ErrorCode])
def test_every_documented_code_is_answered_somewhere(code: ErrorCode) -> None:
    assert code in {c for _, _, c, _ in _uses()}, f"{code} is documented but never used"


def test_no_code_is_a_bare_string() -> None:
    """A code is always ``ErrorCode.X`` (mypy checks the name), never ``code="..."``."""
    for path, tree in _trees().items():
        for node in ast.walk(tree):
            pairs = [(k.arg, k.value) for k in node.keywords] if isinstance(node, ast.Call) \
                else [(ast.unparse(t), node.value) for t in node.targets] \
                if isinstance(node, ast.Assign) else []
            for name, value in pairs:
                assert not (name == "code" and isinstance(value, ast.Constant)
                            and isinstance(value.value, str)), f"{path}: {ast.unparse(node)}"


def test_the_openapi_document_declares_the_error_body(client: TestClient) -> None:
    schema = client.get(f"{API}/openapi.json").json()
    parts = schema["components"]["schemas"]
    body = parts["ErrorBody"]
    assert set(body["required"]) >= {"code", "message"}
    code = body["properties"]["code"]
    enum = parts[code["$ref"].rsplit("/", 1)[-1]]["enum"] if "$ref" in code else code["enum"]
    assert sorted(enum) == sorted(documented())
    for path, ops in schema["paths"].items():
        for method, op in ops.items() if path != f"{API}/health" else ():
            for status in ("401", "404", "422"):
                ref = op["responses"][status]["content"]["application/json"]["schema"]["$ref"]
                assert ref.endswith("/ErrorBody"), (method, path, status)
