"""Every ``/api/v1/viewer`` route shows a token only its own 3D-view browsers, and only runs it
may read; a route added without a scoping check here fails ``test_every_viewer_route_is_walked``.

A real server, three tokens (two viewers, one operator) and two real browsers (websocket clients
that speak viser's protocol): ``a`` signed in with viewer ``A``, ``b`` with operator ``B``; viewer
``C`` has none. The oracles are the browsers themselves (what each was sent), the owners' own
listings, and ``GET /api/v1/runs/{id}`` for what a token may read.
"""

from __future__ import annotations

import json
import secrets
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import httpx
import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute

from tests.vsl_lab.conftest import ADMIN, ServerProcess, auth, free_port
from tests.vsl_lab.viser_client import ViserClient
from vsl_lab.api.app import API, create_app
from vsl_lab.api.routes.viewer import router as viewer_router
from vsl_lab.settings import Settings

pytestmark = pytest.mark.safety
VIEWER = "/api/v1/viewer"


def eventually(check: Callable[[], Any], timeout_s: float = 30.0, what: str = "") -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if value := check():
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what or check}")


@dataclass
class World:
    """The server, who holds which token, which browsers each token signed in, and the run
    each browser was last told to show (by its owner)."""

    srv: ServerProcess
    tokens: dict[str, str]
    """name → secret: A (viewer), B (operator), C (viewer), admin."""
    runs: list[int]
    browsers: dict[str, dict[int, ViserClient]] = field(default_factory=dict)
    """token name → client id → its browser."""
    shown: dict[int, int | None] = field(default_factory=dict)
    """client id → the run its owner put there (None: none)."""
    _ticks: int = 0

    @property
    def port(self) -> int:
        return int(self.get("A", "").json()["url"].rsplit(":", 1)[1])

    def get(self, who: str, path: str) -> httpx.Response:
        return httpx.get(f"{self.srv.url}{VIEWER}{path}", headers=auth(self.tokens[who]),
                         timeout=30)

    def post(self, who: str, path: str, body: dict[str, Any] | None = None) -> httpx.Response:
        return httpx.post(f"{self.srv.url}{VIEWER}{path}", headers=auth(self.tokens[who]),
                          json=body, timeout=30)

    def own(self, who: str) -> set[int]:
        if who == "admin":
            return {cid for mine in self.browsers.values() for cid in mine}
        return set(self.browsers.get(who, {}))

    def others(self, who: str) -> set[int]:
        return {cid for name, mine in self.browsers.items() if name != who for cid in mine}

    def listed(self, who: str) -> set[int]:
        r = self.get(who, "/replay")
        assert r.status_code == 200, r.text
        return {c["client_id"] for c in r.json()["clients"]}

    def sign_in(self, who: str) -> int:
        """A new browser signed in with ``who``'s ticket; its client id."""
        before = self.listed("admin")
        ticket = self.post(who, "/ticket")
        assert ticket.status_code == 200, ticket.text
        ws = ViserClient(self.port)
        ws.sign_in(ticket.json()["ticket"])
        ws.wait_gui("run id")
        (cid,) = eventually(lambda: self.listed("admin") - before, what="the new browser")
        self.browsers.setdefault(who, {})[cid] = ws
        self.shown[cid] = None
        return cid

    def settle(self, owner: str, cid: int) -> int:
        """How many messages browser ``cid`` holds once everything sent to it so far has
        arrived: its owner moves it to a new time on the same run (no run data, only its
        clock), and viser delivers a browser's messages in order."""
        self._ticks += 1
        run = self.shown[cid]
        assert run is not None
        r = self.post(owner, "/replay", {**replay_body(run, cid), "t_s": self._ticks * 5e-4})
        assert r.status_code == 200, r.text
        clock = f"t = {r.json()['clients'][0]['t_s']:.6f} s"
        ws = self.browsers[owner][cid]
        return int(eventually(lambda: clock in ws.texts() and len(ws.received()),
                              what=f"browser {cid}'s clock at {clock}"))

    def sign_off(self, who: str, cid: int) -> None:
        self.browsers[who].pop(cid).close()
        self.shown.pop(cid)
        eventually(lambda: cid not in self.listed("admin"), what=f"browser {cid} to leave")


def client_ids(body: Any) -> set[int]:
    """Every ``client_id`` anywhere in a JSON answer: the generic leak detector."""
    if isinstance(body, dict):
        found = {int(body["client_id"])} if isinstance(body.get("client_id"), int) else set()
        return found.union(*(client_ids(v) for v in body.values()))
    if isinstance(body, list):
        return set().union(*(client_ids(v) for v in body))
    return set()


def replay_body(run_id: int, client_id: int | None) -> dict[str, Any]:
    return {"run_id": run_id, "t_s": 0.0, "speed": 1.0, "playing": False, "client_id": client_id}


def run_data(messages: list[dict]) -> list[dict]:
    """What carries a run to a browser: its plots."""
    return [m for m in messages if m.get("type") == "GuiUplotMessage"]


OUTSIDERS = ("A", "B", "C")  # every non-admin token, each an outsider to the others' browsers


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Iterator[World]:
    tmp = tmp_path_factory.mktemp("viewer_scoping")
    srv = ServerProcess(tmp / "lab.sqlite3", tmp / "server.log")
    srv.env["VSL_LAB_VIEWER_ENABLED"] = "true"
    srv.env["VSL_LAB_VIEWER_PORT"] = str(free_port())
    srv.start()
    w: World | None = None
    try:
        with srv.client() as c:
            tokens = {"admin": ADMIN}
            for name, role in (("A", "viewer"), ("B", "operator"), ("C", "viewer")):
                r = c.post("/api/v1/tokens", json={"name": f"{name}-{secrets.token_hex(3)}",
                                                   "role": role})
                assert r.status_code == 201, r.text
                tokens[name] = r.json()["token"]
            runs = []
            for speed in (0.3, 0.4):  # before any browser: an ended run opens in followers
                item = c.post("/api/v1/queue/items", json={
                    "kind": "impact", "covering": "foam", "impact_speed_m_s": speed}).json()
                done = eventually(lambda i=item: (x := c.get(f"/api/v1/queue/items/{i['id']}")
                                                  .json())["state"] == "completed" and x,
                                  120, "an impact")
                runs.append(int(done["run_id"]))
        w = World(srv, tokens, runs)
        a, b = w.sign_in("A"), w.sign_in("B")
        for who, cid, run, target in (("A", a, runs[0], a), ("B", b, runs[1], None)):
            r = w.post(who, "/replay", replay_body(run, target))
            assert r.status_code == 200 and client_ids(r.json()) == {cid}, r.text
            w.shown[cid] = run
        yield w
    finally:
        for mine in (w.browsers.values() if w is not None else ()):
            for ws in mine.values():
                ws.close()
        srv.stop()


def assert_scoped(w: World, who: str, body: Any, route: str) -> None:
    leaked = client_ids(body) & w.others(who) if who != "admin" else set()
    assert not leaked, f"{route} shows token {who} the browsers {leaked} of another token"


def assert_readable(w: World, who: str, run_ids: set[int], route: str) -> None:
    for run_id in run_ids:
        r = httpx.get(f"{w.srv.url}/api/v1/runs/{run_id}", headers=auth(w.tokens[who]),
                      timeout=30)
        assert r.status_code == 200, f"{route} shows token {who} run {run_id} it cannot read"


# -- one check per route ---------------------------------------------------------------------
def check_info(w: World) -> None:
    for who in (*OUTSIDERS, "admin"):
        r = w.get(who, "")
        assert r.status_code == 200, r.text
        assert_scoped(w, who, r.json(), "GET /viewer")
        assert set(r.json()) == {"enabled", "url"}  # nothing about anyone's browsers


def check_scene(w: World) -> None:
    for who in (*OUTSIDERS, "admin"):
        r = w.get(who, "/scene")
        assert r.status_code == 200, r.text
        body = r.json()
        assert_scoped(w, who, body, "GET /viewer/scene")
        clients = {c["client_id"]: c for c in body["clients"]}
        assert set(clients) == w.own(who), (who, set(clients))  # its own: all of them
        for cid, c in clients.items():
            assert c["replay_run_id"] == w.shown[cid] and c["nodes"], (who, cid)
        shown = {c["replay_run_id"] for c in clients.values()} | {
            c["live"]["run_id"] for c in clients.values() if c["live"]}
        assert_readable(w, who, shown - {None}, "GET /viewer/scene")


def check_replay_state(w: World) -> None:
    for who in (*OUTSIDERS, "admin"):
        r = w.get(who, "/replay")
        assert r.status_code == 200, r.text
        assert_scoped(w, who, r.json(), "GET /viewer/replay")
        states = {c["client_id"]: c["run_id"] for c in r.json()["clients"]}
        assert states == {cid: w.shown[cid] for cid in w.own(who)}, who
        assert_readable(w, who, set(states.values()) - {None}, "GET /viewer/replay")


def check_set_replay(w: World) -> None:
    for who in OUTSIDERS:
        for victim in sorted(w.others(who)):
            owner = next(n for n, mine in w.browsers.items() if victim in mine)
            ws = w.browsers[owner][victim]
            other_run = next(r for r in w.runs if r != w.shown[victim])
            mark = w.settle(owner, victim)
            r = w.post(who, "/replay", replay_body(other_run, victim))
            assert r.status_code == 404 and "your token" in r.json()["message"], r.text
            r = w.post(who, "/replay", replay_body(other_run, None))
            assert r.status_code == 200, r.text
            assert_scoped(w, who, r.json(), "POST /viewer/replay")
            assert client_ids(r.json()) == w.own(who)
            for cid in w.own(who):
                w.shown[cid] = other_run
            after = w.settle(owner, victim)
            assert not run_data(ws.received(mark)[:after - mark]), f"{who} moved {victim}"
            r = w.get(owner, "/replay")
            state = next(c for c in r.json()["clients"] if c["client_id"] == victim)
            assert state["run_id"] == w.shown[victim], f"{who} moved browser {victim}"
    # the owner still moves its own, and an admin any (the oracle that the checks can fail)
    for who, cid in (("A", next(iter(w.own("A")))), ("admin", next(iter(w.own("B"))))):
        r = w.post(who, "/replay", replay_body(w.runs[0], cid))
        assert r.status_code == 200 and client_ids(r.json()) == {cid}, r.text
        w.shown[cid] = w.runs[0]


def check_ticket(w: World) -> None:
    """A ticket signs a browser in for the token it was issued to, and for no other."""
    for who in OUTSIDERS:
        cid = w.sign_in(who)
        r = w.post(who, "/ticket")
        assert_scoped(w, who, r.json(), "POST /viewer/ticket")
        for other in OUTSIDERS:
            assert (cid in w.listed(other)) == (other == who), (who, other)
        assert cid in w.listed("admin")
        w.sign_off(who, cid)


def _first_replay_event(w: World, who: str, after: Callable[[], None] | None = None,
                        want: Callable[[dict], bool] = lambda _: True) -> dict:
    """The first ``replay`` event of ``who``'s timeline stream that ``want`` accepts (``after``
    runs once the stream has sent its first event)."""
    with httpx.stream("GET", f"{w.srv.url}{VIEWER}/replay/events", params={"max_seconds": 20},
                      headers=auth(w.tokens[who]), timeout=30) as r:
        assert r.status_code == 200, r.read()
        kind = None
        for line in r.iter_lines():
            if line.startswith("event: "):
                kind = line[7:]
            elif line.startswith("data: ") and kind == "replay":
                body = json.loads(line[6:])
                if after is not None:
                    after()
                    after = None
                if want(body):
                    return body
    raise AssertionError(f"{who}'s stream ended without the event wanted")


def check_replay_stream(w: World) -> None:
    """The pushed timeline shows a token its own browsers (an admin: all), as GET does, and
    what its owner's move does to them."""
    for who in (*OUTSIDERS, "admin"):
        body = _first_replay_event(w, who)
        assert_scoped(w, who, body, "GET /viewer/replay/events")
        assert {c["client_id"]: c["run_id"] for c in body["clients"]} == {
            cid: w.shown[cid] for cid in w.own(who)}, who
    cid = next(iter(w.own("A")))
    t = 0.000123 + w._ticks * 1e-6
    moved = _first_replay_event(
        w, "A", after=lambda: w.post("A", "/replay", {**replay_body(w.shown[cid], cid),
                                                     "t_s": t}),
        want=lambda b: any(c["client_id"] == cid and abs(c["t_s"] - t) < 1e-4
                           for c in b["clients"]))
    assert_scoped(w, "A", moved, "GET /viewer/replay/events")


CHECKS: dict[tuple[str, str], Callable[[World], None]] = {
    ("GET", f"{VIEWER}/replay/events"): check_replay_stream,
    ("GET", VIEWER): check_info,
    ("GET", f"{VIEWER}/scene"): check_scene,
    ("GET", f"{VIEWER}/replay"): check_replay_state,
    ("POST", f"{VIEWER}/replay"): check_set_replay,
    ("POST", f"{VIEWER}/ticket"): check_ticket,
}


def viewer_routes(tmp_path) -> set[tuple[str, str]]:
    """(method, path) of every route under ``/api/v1/viewer``: the app's OpenAPI document
    (routes from any router), and the viewer router's own routes (those left out of the
    document, and websockets, too)."""
    app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 'routes.sqlite3'}"))
    routes = {(method.upper(), path) for path, ops in app.openapi()["paths"].items()
              if path.startswith(VIEWER) for method in ops}
    for route in viewer_router.routes:
        path = API + str(getattr(route, "path", ""))
        if isinstance(route, APIRoute):
            routes |= {(method, path) for method in route.methods}
        elif isinstance(route, APIWebSocketRoute):
            routes.add(("WEBSOCKET", path))
        else:
            routes.add((type(route).__name__, path))
    return routes


def test_every_viewer_route_is_walked(tmp_path):
    routes = viewer_routes(tmp_path)
    unknown = routes - set(CHECKS)
    assert not unknown, (f"viewer routes without a scoping check: {sorted(unknown)}; add one "
                         "to CHECKS in this module (what may another token see or do?)")
    assert set(CHECKS) <= routes, f"checks of routes that are gone: {set(CHECKS) - routes}"


@pytest.mark.parametrize("route", sorted(CHECKS), ids=lambda r: " ".join(r))
def test_a_viewer_route_shows_a_token_only_its_own_browsers(world, route):
    CHECKS[route](world)
    check_replay_state(world)  # and nothing it did moved what another token's browser shows
