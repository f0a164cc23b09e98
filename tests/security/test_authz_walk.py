"""Every route in the OpenAPI schema, with no token, a viewer's, an operator's and an admin's."""

import re

import pytest

from tests.vsl_lab.conftest import auth, make_token

MUTATING = {"post", "patch", "put", "delete"}
PUBLIC = {("get", "/api/v1/health")}
ADMIN_ONLY = re.compile(r"^/api/v1/(tokens|audit)")
ADMIN_ONLY_ROUTES = {("delete", "/api/v1/runs/{run_id}"),  # deleting runs
                     ("post", "/api/v1/runs/delete")}
READ_ONLY_POSTS = {"/api/v1/plan",  # a viewer may preview a plan: it changes nothing
                   "/api/v1/viewer/ticket",  # and get a ticket to the 3D view: read only
                   "/api/v1/viewer/replay",  # and move its own 3D views' replay: no rig
                   "/api/v1/sweeps/expand",  # and expand a sweep: nothing is queued
                   "/api/v1/sweeps/preview"}  # and dry-run a design: nothing is queued


def _routes(client):
    schema = client.get("/api/v1/openapi.json").json()
    for path, ops in schema["paths"].items():
        for method in ops:
            yield method, path


def _call(client, method, path, token):
    concrete = re.sub(r"\{[^}]+\}", "999999", path)  # unknown ids: never revoke our own token
    headers = auth(token) if token else {"Authorization": ""}
    kwargs = {"headers": headers}
    if method in ("post", "patch", "put"):
        kwargs["json"] = {}
    if path.endswith("/events"):
        kwargs["params"] = {"max_seconds": 0.2}
    return client.request(method.upper(), concrete, **kwargs)


def test_every_route_checks_the_role(client):
    tokens = {"viewer": make_token(client, "viewer"), "operator": make_token(client, "operator"),
              "admin": client.headers["Authorization"].split()[1]}
    client.post("/api/v1/queue/pause")  # nothing runs while we walk
    seen = 0
    for method, path in _routes(client):
        seen += 1
        if (method, path) in PUBLIC:
            assert _call(client, method, path, None).status_code == 200
            continue
        assert _call(client, method, path, None).status_code == 401, (method, path)
        viewer = _call(client, method, path, tokens["viewer"]).status_code
        operator = _call(client, method, path, tokens["operator"]).status_code
        admin = _call(client, method, path, tokens["admin"]).status_code
        if ADMIN_ONLY.match(path) or (method, path) in ADMIN_ONLY_ROUTES:
            assert viewer == 403 and operator == 403, (method, path)
            assert admin not in (401, 403), (method, path)
        elif method in MUTATING and path not in READ_ONLY_POSTS:
            assert viewer == 403, (method, path, viewer)
            assert operator not in (401, 403), (method, path, operator)
        else:
            assert viewer not in (401, 403), (method, path, viewer)
        for status in (viewer, operator, admin):
            assert status < 500, (method, path, status)
    assert seen >= 25
    assert ADMIN_ONLY_ROUTES <= set(_routes(client))


@pytest.mark.parametrize("header", ["Bearer", "Basic abc", "Bearer " + "x" * 5000, "bearer  "])
def test_malformed_authorization_headers(client, header):
    r = client.get("/api/v1/queue/items", headers={"Authorization": header})
    assert r.status_code == 401 and r.json()["message"]
