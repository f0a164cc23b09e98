"""The 3D view (viser): the arm drawn from the PRBM geometry, the dummy head, live and replay.

It is a display. It binds to 127.0.0.1 unless configured, holds no database session of a
request (stored runs come through a loader function the lab gives it, ended runs through the
events stream), and offers no control that moves the rig.

Every browser that connects gets the arm at rest and a ticket field, nothing else: no run data
and no live state. A ticket (``POST /api/v1/viewer/ticket``, single use, short-lived) makes that
browser's connection authorised for the token it was issued to: typed into the field, or carried
in the websocket's address (``?vsl_ticket=…``; the dashboard opens the view so, signed in in
one click), redeemed as the connection opens, so a reconnect with a spent ticket is refused.
Each authorised browser gets its own scene (client-scoped nodes that shadow the shared ones)
and its own controls (:mod:`vsl_lab.viewer.client_view`), so no browser changes what another
sees. The token is re-checked while the connection lasts; a revoked token signs the browser out.

The API moves a browser's replay (``POST /api/v1/viewer/replay``, :meth:`Viewer.set_replay`):
one browser, or every browser signed in with the caller's token, and those that token signs in
within ``PENDING_S``, so "open in 3D" on the dashboard works before the 3D page has connected.
Nobody moves, lists or reads the scene of a browser signed in with another token, except an
admin: every route goes through :meth:`Viewer.visible_to`. A run that ends while a browser
follows live is opened there for replay: played at once if the browser could not watch it live
(it was not paced), paused if it did.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Protocol
from urllib.parse import parse_qs, urlsplit

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from vsl.params import RigParams
from vsl_lab.db.models import ApiToken
from vsl_lab.errors import Conflict, NotFound
from vsl_lab.schemas import RunPublic
from vsl_lab.services import runs
from vsl_lab.services.artifacts import SeriesStore
from vsl_lab.services.auth import Principal
from vsl_lab.services.events import EventBus
from vsl_lab.services.tickets import TicketBook
from vsl_lab.settings import Settings
from vsl_lab.viewer.client_view import ClientView, Loader, TokenCheck
from vsl_lab.viewer.replay import Replay
from vsl_lab.viewer.scene import ArmScene
from vsl_lab.viewer.timeline import Changes

__all__ = ["PENDING_S", "URL_TICKET", "Viewer", "ViewerHost", "start_viewer"]
log = logging.getLogger(__name__)
FRAME_HZ = 60.0
RECHECK_S = 1.0
EVENTS_POLL_S = 0.2
PENDING_S = 120.0
"""How long a replay command for every browser waits for browsers that sign in later [s]."""
AUTO_SPEED = {"impact": 0.05, "motion": 1.0}
"""Speed of the automatic replay of an ended run (an impact's record is a fraction of a s)."""
CACHE_S = 30.0
"""How long the last ended run loaded is reused without reading it again [s]."""
SHARED_LABEL = "VSL Lab: open this view from the dashboard to see runs"
URL_TICKET = "vsl_ticket"
"""The query parameter of the websocket's address that carries a ticket."""
MAX_TICK_S = 0.1
"""Most replay time a late frame catches up on, × speed [s of wall clock]."""


def url_ticket(path: str | None) -> str | None:
    """The ticket in a websocket request's path (``/?vsl_ticket=vslt_…``), or None."""
    if not path:
        return None
    values = parse_qs(urlsplit(path).query).get(URL_TICKET)
    return values[0] if values else None


class Viewer:
    """The viser server: a shared scene at rest, and one ``ClientView`` per browser."""

    def __init__(self, server: Any, loader: Loader, tickets: TicketBook | None = None,
                 token_valid: TokenCheck | None = None, params: RigParams | None = None,
                 events: EventBus | None = None) -> None:
        self.server = server
        self.loader = loader
        self.tickets = tickets or TicketBook()
        self.token_valid: TokenCheck = token_valid or (lambda _: True)
        self.params = params or RigParams()
        self.events = events
        self._last_event = events.latest_id if events is not None else 0
        self.scene = ArmScene(server, self.params, label=SHARED_LABEL)  # what anyone sees
        position, look_at = self.scene.aim()
        try:
            server.initial_camera.position = tuple(position)
            server.initial_camera.look_at = tuple(look_at)
        except AttributeError:  # older viser
            pass
        self._live: dict[str, Any] | None = None
        self._lock = threading.Lock()
        self._clients: dict[int, ClientView] = {}
        self._pending: dict[int, tuple[dict[str, Any], float]] = {}  # token id → command
        self._ended: set[int] = set()
        self._cache: tuple[Replay, float] | None = None
        self._stop = threading.Event()
        self.changes = Changes()
        """Bumped whenever what a browser's view shows changes (the timeline stream waits)."""
        self.frames_sent = 0
        self.auto_replays = 0
        self.last_latency_s: float | None = None
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)
        self._thread = threading.Thread(target=self._loop, name="vsl-lab-viewer", daemon=True)
        self._thread.start()

    def _connect(self, client: Any) -> None:
        view = ClientView(self, client)
        with self._lock:
            self._clients[int(client.client_id)] = view
        path = getattr(self.server, "request_path", lambda _: None)(int(client.client_id))
        secret = url_ticket(path)
        if secret is not None:
            view.redeem(secret, from_url=True)
        self.changed()

    def _disconnect(self, client: Any) -> None:
        with self._lock:
            self._clients.pop(int(client.client_id), None)
        self.changed()

    def changed(self) -> None:
        """What a browser's view shows has changed: wake the timeline streams."""
        self.changes.bump()

    def clients(self) -> list[ClientView]:
        with self._lock:
            return list(self._clients.values())

    def authorised(self) -> list[ClientView]:
        return [v for v in self.clients() if v.principal is not None and v.scene is not None]

    def draw(self, scene: ArmScene, v: dict[str, float], label: str) -> None:
        scene.update(v.get("q1_rad", 0.0), v.get("q2_rad", 0.0),
                     v.get("k_link_n_per_m", self.params.k_link_max_n_per_m),
                     v.get("head_position_m", 0.0), v.get("contact_force_n", 0.0), label)

    # -- the replay API ------------------------------------------------------------------
    def open_run(self, run_id: int) -> Replay:
        """A replay of a stored run (``NotFound`` for an unknown id). The last ended run
        loaded is kept for ``CACHE_S``: the dashboard posts its cursor's time as it moves."""
        with self._lock:
            cached = self._cache
        if (cached is not None and cached[0].run_id == run_id
                and time.monotonic() - cached[1] < CACHE_S):
            return self._copy(cached[0])
        run, t, data = self.loader(run_id)
        if len(t) == 0:
            raise Conflict(f"run {run_id} has no stored samples to replay (its status is "
                           f"{run.get('status')!r}; metrics-only runs keep none)")
        replay = Replay(run, t, data, float(run["sample_rate_hz"] or 1.0))
        if run.get("status") not in ("running", "queued"):  # its samples will not change
            with self._lock:
                self._cache = (replay, time.monotonic())
        return replay

    def visible_to(self, caller: Principal) -> list[ClientView]:
        """The signed-in browsers ``caller`` may see and move: those signed in with its token
        (an admin: every one)."""
        return [v for v in self.authorised() if caller.role == "admin"
                or (v.principal is not None and v.principal.token_id == caller.token_id)]

    def set_replay(self, run_id: int, t_s: float | None, speed: float, playing: bool,
                   client_id: int | None, caller: Principal,
                   step: int = 0) -> list[dict[str, Any]]:
        """Show ``run_id`` at ``t_s`` in one browser, or in every browser signed in with the
        caller's token (and in those it signs in within ``PENDING_S``); the states of the
        browsers it reached. ``t_s`` None: where a browser showing that run is (its start in
        one that loads it)."""
        views = self.visible_to(caller)
        if client_id is not None:
            views = [v for v in views if int(v.client.client_id) == client_id]
            if not views:
                known = sorted(int(v.client.client_id) for v in self.visible_to(caller))
                raise NotFound(f"no 3D-view browser with client_id {client_id} signed in with "
                               f"your token; yours now: {known or 'none'} "
                               "(GET /api/v1/viewer/replay)")
        else:
            views = [v for v in views if v.principal is not None
                     and v.principal.token_id == caller.token_id]
        first = self.open_run(run_id)
        command = {"run_id": run_id, "t_s": t_s, "speed": speed, "playing": playing}
        if client_id is None:
            with self._lock:
                self._pending[caller.token_id] = (command, time.monotonic())
        for view in views:
            shown = view.replay
            same = shown is not None and shown.run_id == run_id
            view.set_state(None if same else self._copy(first), t_s, speed, playing, step)
        return [v.state() for v in views]

    @staticmethod
    def _copy(replay: Replay) -> Replay:
        """The same run (arrays shared) on a clock of its own."""
        return Replay(replay.run, replay.t, replay.data, replay.sample_rate_hz)

    def replay_states(self, caller: Principal) -> list[dict[str, Any]]:
        return [v.state() for v in self.visible_to(caller)]

    def pending(self, token_id: int) -> dict[str, Any] | None:
        with self._lock:
            entry = self._pending.get(token_id)
            if entry is None or time.monotonic() - entry[1] > PENDING_S:
                return None
            return dict(entry[0])

    def signed_in(self, view: ClientView) -> None:
        """A browser has just signed in: open its token's latest command for all its browsers."""
        command = self.pending(view.principal.token_id) if view.principal is not None else None
        if command is None:
            return
        try:
            view.set_state(self.open_run(command["run_id"]), command["t_s"],
                           command["speed"], command["playing"])
        except Exception:  # the run was deleted meanwhile, say
            log.warning("could not open run %s in a new browser", command["run_id"],
                        exc_info=True)

    # -- live ----------------------------------------------------------------------------
    def on_samples(self, run_id: int, channels: list[str], samples: np.ndarray,
                   sample_rate_hz: float, start_index: int) -> None:
        """Called by the run sink with each block; one row is kept for the next frame: the
        latest, or, if the contact force was above zero since the last frame, the row of the
        largest force (a rigid contact lasts 8 ms, half a frame: it would be missed)."""
        j = samples.shape[0] - 1
        force = 0.0
        if "contact_force_n" in channels:
            column = samples[:, channels.index("contact_force_n")]
            peak = int(np.argmax(column))
            if column[peak] > 0:
                j, force = peak, float(column[peak])
        with self._lock:
            prev = self._live
            if (prev is not None and not prev["drawn"] and prev["run_id"] == run_id
                    and prev["force"] > 0 and prev["force"] >= force):
                return  # the contact's strongest moment waits for its frame
            self._live = {"run_id": run_id, "channels": channels, "row": samples[j].copy(),
                          "t": (start_index + j) / sample_rate_hz, "force": force,
                          "received": time.monotonic(), "drawn": False}

    def _ended_runs(self) -> list[int]:
        """Runs that ended (completed or aborted) since the last look, from the events."""
        if self.events is None:
            return []
        ended = []
        for event in self.events.since(self._last_event):
            self._last_event = max(self._last_event, int(event.id))
            data = event.data or {}
            if (event.type == "item" and data.get("run_id") is not None
                    and data.get("state") in ("completed", "aborted")):
                ended.append(int(data["run_id"]))
        with self._lock:  # a live block of an ended run, drawn late, must not hide its replay
            self._ended = (self._ended | set(ended)) if len(self._ended) < 1000 else set(ended)
        return ended

    def replay_ended(self, run_id: int) -> int:
        """Open an ended run in each browser that follows live: played at once where it was
        not watched live (it was not paced), paused at the first contact (an impact) or at its
        end where it was. How many browsers it was opened in."""
        views = [v for v in self.authorised() if v.scene is not None and v.follow.value]
        if not views:
            return 0
        try:
            replay = self.open_run(run_id)
        except Exception:  # a run without samples (metrics only), say
            log.info("run %s ended; nothing to replay", run_id, exc_info=True)
            return 0
        kind = str(replay.run["kind"])
        speed = AUTO_SPEED.get(kind, 1.0)
        took = replay.duration_s * 1e3
        unwatched = (f"Run {run_id} ({kind}) ended before it could be watched live (its "
                     f"{took:.0f} ms record was computed, not paced in real time): replaying it "
                     f"now at ×{speed:g}. Tick **follow live** to watch the next run.")
        watched = (f"Run {run_id} ({kind}) ended: loaded for replay, paused at "
                   + ("the first contact" if kind == "impact" else "its end")
                   + f"; press **Play / pause** (speed ×{speed:g}) or step sample by sample.")
        opened = 0
        for view in views:
            replay_i = self._copy(replay)
            replay_i.set_speed(speed)
            with view.lock:
                if view.scene is None or not view.follow.value:  # it loaded a run meanwhile
                    continue
                seen = view.watched_live(replay.run)
                if not seen:
                    replay_i.play(True)
                elif kind == "impact":
                    replay_i.seek(0.0)  # an impact's clock starts at the first contact
                else:
                    replay_i.seek(replay_i.t_last_s)
                opened += view.open_replay(replay_i, watched if seen else unwatched,
                                           follow=True)
        self.auto_replays += opened > 0
        return opened

    def _loop(self) -> None:
        period = 1.0 / FRAME_HZ
        deadline = time.monotonic()
        last_tick = deadline
        next_check = deadline + RECHECK_S
        next_events = deadline + EVENTS_POLL_S
        while True:  # frames on a fixed 60 Hz grid, whatever drawing takes
            deadline += period
            if self._stop.wait(max(0.0, deadline - time.monotonic())):
                return
            if time.monotonic() - deadline > period:
                deadline = time.monotonic()  # fell behind: skip, do not burst
            with self._lock:
                live = self._live
                if live is None or live["drawn"] or live["run_id"] in self._ended:
                    live = None
                else:
                    live["drawn"] = True
            views = self.authorised()
            now = time.monotonic()  # replays advance by the time that passed, not by a frame
            elapsed, last_tick = min(MAX_TICK_S, now - last_tick), now
            if live is not None:
                self.frames_sent += 1
            for view in views:
                try:
                    if live is not None:
                        view.draw_live(live)
                    view.tick(elapsed)
                except Exception:  # a browser that just left: its handles are gone
                    log.debug("viewer client %s", view.client.client_id, exc_info=True)
            if live is not None:
                self.last_latency_s = time.monotonic() - live["received"]
            if time.monotonic() >= next_events:
                next_events = time.monotonic() + EVENTS_POLL_S
                self._poll_events()
            if time.monotonic() >= next_check:
                next_check = time.monotonic() + RECHECK_S
                for view in views:
                    assert view.principal is not None
                    if not self.token_valid(view.principal.token_id):
                        view.sign_out("your token was revoked; sign in again")

    def _poll_events(self) -> None:
        try:
            ended = self._ended_runs()
            if ended:  # a sweep ends many: the latest is the one worth showing
                self.replay_ended(ended[-1])
        except Exception:
            log.warning("the viewer could not read the events", exc_info=True)

    def describe(self, caller: Principal) -> dict[str, Any]:
        """The shared scene (no run data), and the scenes, cameras and replays of the
        browsers ``caller`` may see (:meth:`visible_to`): one rule for every route."""
        return {"nodes": self.scene.describe(),
                "clients": [v.describe() for v in self.visible_to(caller)]}

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.server.stop()


def _server_class() -> type:
    import viser

    class LabViserServer(viser.ViserServer):
        """viser without its share tunnel. Any websocket client may ask a ViserServer to
        publish itself on share.viser.studio (a ``ShareUrlRequest`` message: a local process,
        or any web page through the browser, since viser does not check the origin); the
        lab's viewer stays where it is bound."""

        refused_share_requests = 0

        def request_path(self, client_id: int) -> str | None:
            """The path (with its query) of client ``client_id``'s websocket request. viser
            1.1 has no public API for it; its websocket server keeps each live connection
            (``websockets`` ``ServerConnection``, whose ``request.path`` it is) from before
            the connect callbacks run. None if that changes (``tests/vsl_lab/viewer`` fails)."""
            try:
                connection = self._websock_server._live_connections.get(client_id)
                request = connection.request if connection is not None else None
                return str(request.path) if request is not None else None
            except AttributeError:
                log.warning("viser no longer exposes a connection's request path: a ticket "
                            "in the 3D view's address is ignored (paste it instead)")
                return None

        def request_share_url(self, verbose: bool = True) -> str | None:
            self.refused_share_requests += 1
            log.warning("refused a request to publish the 3D viewer through a share URL")
            return None

    return LabViserServer


class ViewerHost(Protocol):
    """What :func:`start_viewer` uses of the process that starts it (:class:`vsl_lab.lab.Lab`);
    owned here, so the viewer needs no import of the lab."""

    @property
    def settings(self) -> Settings: ...

    @property
    def factory(self) -> sessionmaker[Session]: ...

    @property
    def bus(self) -> EventBus: ...

    @property
    def series(self) -> SeriesStore: ...


def start_viewer(lab: ViewerHost) -> Viewer | None:
    """Start viser on the configured host and port with the arm scene (None on failure)."""
    try:
        server = _server_class()(host=lab.settings.viewer_host, port=lab.settings.viewer_port,
                                 label="VSL Lab", verbose=False)
        server.gui.configure_theme(show_share_button=False)
        try:  # docked, the panel takes its width from the canvas: it never covers the scene
            server.gui.main_panel.dock_right()
        except AttributeError:  # viser < 1.1: the panel floats over the scene
            log.warning("this viser cannot dock the control panel")
    except Exception:  # the API must come up even if the viewer cannot
        log.exception("the 3D viewer could not start")
        return None

    def loader(run_id: int) -> tuple[dict[str, Any], np.ndarray, dict[str, np.ndarray]]:
        with lab.factory() as session:
            run = RunPublic.model_validate(runs.get_run(session, run_id)).model_dump()
            t, data = runs.series(session, lab.series, run_id, None, None, None, 1)
        return run, t, {k: v.astype(float) for k, v in data.items()}

    def token_valid(token_id: int) -> bool:
        with lab.factory() as session:
            row = session.get(ApiToken, token_id)
            return row is not None and row.revoked_at is None

    tickets = TicketBook(lab.settings.viewer_ticket_ttl_s)
    viewer = Viewer(server, loader, tickets, token_valid, events=lab.bus)
    log.info("3D viewer on http://%s:%d", lab.settings.viewer_host, server.get_port())
    return viewer
