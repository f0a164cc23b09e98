"""The 3D view (viser): the arm drawn from the PRBM geometry, the dummy head, live and replay.

It is a display. It binds to 127.0.0.1 unless configured, holds no database session (stored
runs come through a loader function the lab gives it), and offers no control that moves the rig.

Every browser that connects gets the arm at rest and a ticket field, nothing else: no run data
and no live state. A ticket (``POST /api/v1/viewer/ticket``, single use, short-lived) makes that
browser's connection authorised for the token it was issued to. Each authorised browser gets its
own scene (client-scoped nodes that shadow the shared ones) and its own controls (run id, time
slider, play/pause, deflection exaggeration, follow live), so no browser changes what another
sees. The token is re-checked while the connection lasts; a revoked token signs the browser out.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from vsl.params import RigParams
from vsl_lab.services.auth import Principal
from vsl_lab.services.tickets import TICKET_LENGTH, TICKET_PREFIX, TicketBook, TicketRefused
from vsl_lab.viewer_scene import ArmScene, stiffness_color

if TYPE_CHECKING:
    from vsl_lab.lab import Lab

__all__ = ["ArmScene", "ClientView", "Viewer", "start_viewer", "stiffness_color"]
log = logging.getLogger(__name__)
Loader = Callable[[int], tuple[dict[str, Any], np.ndarray, dict[str, np.ndarray]]]
"""run id → (run as a dict, t [s], channels)."""
TokenCheck = Callable[[int], bool]
"""token id → whether the token is still valid (not revoked)."""
FRAME_HZ = 60.0
RECHECK_S = 1.0
SIGN_IN = ("This view shows runs only to someone the lab's API has authorised. Open the "
           "dashboard's **3D view** page, copy the ticket shown there and paste it here.")
SHARED_LABEL = "VSL Lab: paste a ticket from the dashboard to see runs"


class ClientView:
    """One browser's connection: signed out (ticket field) or signed in (its own scene)."""

    def __init__(self, viewer: Viewer, client: Any) -> None:
        self.viewer, self.client = viewer, client
        self.principal: Principal | None = None
        self.scene: ArmScene | None = None
        self.replay: tuple[dict[str, Any], np.ndarray, dict[str, np.ndarray]] | None = None
        self.replay_run_id: int | None = None
        self.playing = False
        self.plots: list[Any] = []
        self.lock = threading.RLock()
        self._gui: list[Any] = []
        self._tried = ""
        self._show_sign_in("")

    # -- signing in and out -------------------------------------------------------------
    def _show_sign_in(self, message: str) -> None:
        gui = self.client.gui
        folder = gui.add_folder("Sign in")
        with folder:
            self.note = gui.add_markdown(SIGN_IN + (f"\n\n**{message}**" if message else ""))
            self.ticket = gui.add_text("ticket", initial_value="")
            self.open = gui.add_button("Open")
        self._gui = [folder]
        self.open.on_click(lambda _: self.redeem(str(self.ticket.value)))
        self.ticket.on_update(lambda _: self._pasted(str(self.ticket.value)))

    def _pasted(self, value: str) -> None:
        """A whole ticket pasted opens the view at once (no need to press Open)."""
        if value.strip().startswith(TICKET_PREFIX) and len(value.strip()) == TICKET_LENGTH:
            self.redeem(value)

    def redeem(self, secret: str) -> bool:
        with self.lock:
            if self.principal is not None:
                return True
            secret = secret.strip()
            if not secret or secret == self._tried:  # Open overtook the value, or Open after
                return False  # a paste: the first answer stands
            self._tried = secret
            try:
                principal = self.viewer.tickets.redeem(secret)
                if not self.viewer.token_valid(principal.token_id):
                    raise TicketRefused("the token this ticket was issued to was revoked")
            except TicketRefused as exc:
                self.note.content = f"{SIGN_IN}\n\n**Refused: {exc}**"
                self.ticket.value = ""
                return False
            self.principal = principal
            for handle in self._gui:
                handle.remove()
            self._build_controls()
            return True

    def sign_out(self, reason: str) -> None:
        with self.lock:
            if self.principal is None:
                return
            self.principal = None
            self.replay, self.replay_run_id, self.playing = None, None, False
            for handle in [*self.plots, *self._gui]:
                handle.remove()
            self.plots = []
            if self.scene is not None:
                self.scene.remove()  # the shared scene (arm at rest) shows again
                self.scene = None
            self._show_sign_in(reason)

    def _build_controls(self) -> None:
        assert self.principal is not None
        gui = self.client.gui
        self.scene = ArmScene(self.client, self.viewer.params)
        folder = gui.add_folder("Replay")
        with folder:
            self.run_id = gui.add_number("run id", initial_value=0, min=0, step=1)
            self.load = gui.add_button("Load run")
            self.slider = gui.add_slider("time [s]", min=0.0, max=1.0, step=0.001,
                                         initial_value=0.0)
            self.play = gui.add_button("Play / pause")
        self.follow = gui.add_checkbox("follow live", initial_value=True)
        self.exag = gui.add_slider("deflection × ", min=1.0, max=200.0, step=1.0,
                                   initial_value=self.scene.exaggeration)
        self.status = gui.add_markdown(f"Signed in as {self.principal.name} "
                                       f"({self.principal.role}). Live: waiting for a run")
        self._gui = [folder, self.follow, self.exag, self.status]
        self.load.on_click(lambda _: self.load_run(int(self.run_id.value)))
        self.play.on_click(lambda _: self._toggle())
        self.slider.on_update(lambda _: self.show_replay(float(self.slider.value)))
        self.exag.on_update(lambda _: self._set_exaggeration(float(self.exag.value)))

    def _set_exaggeration(self, value: float) -> None:
        if self.scene is not None:
            self.scene.exaggeration = value
            self.show_replay(float(self.slider.value))

    # -- live ---------------------------------------------------------------------------
    def draw_live(self, live: dict[str, Any], frame: int) -> None:
        with self.lock:
            if self.scene is None or not self.follow.value:
                return
            self.viewer.draw(self.scene, live["channels"], live["row"],
                             f"run {live['run_id']} (live) t = {live['t']:.2f} s")
            if frame % 30 == 1:
                self.status.content = f"Live: run {live['run_id']}"

    def tick(self, period: float) -> None:
        with self.lock:
            if not self.playing or self.replay is None or self.scene is None:
                return
            t = float(self.slider.value) + period
            if t >= self.slider.max:
                t, self.playing = float(self.slider.max), False
            self.slider.value = t
        self.show_replay(t)

    # -- replay -------------------------------------------------------------------------
    def load_run(self, run_id: int) -> bool:
        with self.lock:
            if self.principal is None or self.scene is None:
                return False
            if not self.viewer.token_valid(self.principal.token_id):
                self.sign_out("your token was revoked; sign in again")
                return False
            try:
                run, t, data = self.viewer.loader(run_id)
            except Exception as exc:  # an unknown id, say: show it, do not raise
                self.status.content = f"Replay: cannot load run {run_id}: {exc}"
                return False
            self.replay, self.replay_run_id, self.playing = (run, t, data), run_id, False
            self.follow.value = False  # a loaded run stays on screen during a live run
            self.slider.min, self.slider.max = float(t[0]), float(t[-1])
            self.slider.value = float(t[0])
            if run["kind"] == "impact" and "q1_rad" in data:
                force = data["contact_force_n"]
                first = int(np.argmax(force > 0)) if np.any(force > 0) else 0
                self.scene.show_head(float(data["q1_rad"][first]))
            else:
                self.scene.show_head(None)
            self._plots(run, t, data)
            self.status.content = f"Replay: run {run_id} ({run['kind']}), {len(t)} samples"
            self.show_replay(float(t[0]))
            return True

    def _plots(self, run: dict[str, Any], t: np.ndarray, data: dict[str, np.ndarray]) -> None:
        for handle in self.plots:
            handle.remove()
        self.plots = []
        gui = self.client.gui
        step = max(1, len(t) // 2000)
        if "tip_deflection_m" in data:
            psi = run.get("tip_deflection_rms_mm")
            title = "tip deflection [mm]" + (f", ψ = {psi:.3f} mm" if psi else "")
            self.plots.append(gui.add_uplot(
                data=(t[::step], data["tip_deflection_m"][::step] * 1e3),
                series=({"label": "t [s]"}, {"label": "δ_t [mm]", "stroke": "blue"}),
                title=title, aspect=2.0, scales={"x": {"time": False}}))
        if "head_accel_m_s2" in data:
            hic15 = run.get("hic15")
            title = "head acceleration [g]" + (f", HIC15 = {hic15:.3g}" if hic15 else "")
            self.plots.append(gui.add_uplot(
                data=(t[::step], np.abs(data["head_accel_m_s2"][::step]) / 9.8),
                series=({"label": "t [s]"}, {"label": "a [g]", "stroke": "red"}),
                title=title, aspect=2.0, scales={"x": {"time": False}}))

    def show_replay(self, t_s: float) -> None:
        with self.lock:
            if self.replay is None or self.scene is None:
                return
            _, t, data = self.replay
            i = int(np.clip(np.searchsorted(t, t_s), 0, len(t) - 1))
            channels = list(data)
            row = np.array([data[c][i] for c in channels])
            self.viewer.draw(self.scene, channels, row, f"replay t = {t[i]:.3f} s")

    def _toggle(self) -> None:
        self.playing = not self.playing

    def describe(self) -> dict[str, Any]:
        return {"client_id": int(self.client.client_id), "authorised": self.principal is not None,
                "replay_run_id": self.replay_run_id,
                "nodes": self.scene.describe() if self.scene is not None else []}


class Viewer:
    """The viser server: a shared scene at rest, and one ``ClientView`` per browser."""

    def __init__(self, server: Any, loader: Loader, tickets: TicketBook | None = None,
                 token_valid: TokenCheck | None = None, params: RigParams | None = None) -> None:
        self.server = server
        self.loader = loader
        self.tickets = tickets or TicketBook()
        self.token_valid: TokenCheck = token_valid or (lambda _: True)
        self.params = params or RigParams()
        self.scene = ArmScene(server, self.params, label=SHARED_LABEL)  # what anyone sees
        try:  # look at the arm from above and in front
            server.initial_camera.position = (0.15, -0.55, 0.55)
            server.initial_camera.look_at = (0.1, 0.1, 0.0)
        except AttributeError:  # older viser
            pass
        self._live: dict[str, Any] | None = None
        self._lock = threading.Lock()
        self._clients: dict[int, ClientView] = {}
        self._stop = threading.Event()
        self.frames_sent = 0
        self.last_latency_s: float | None = None
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)
        self._thread = threading.Thread(target=self._loop, name="vsl-lab-viewer", daemon=True)
        self._thread.start()

    def _connect(self, client: Any) -> None:
        view = ClientView(self, client)
        with self._lock:
            self._clients[int(client.client_id)] = view

    def _disconnect(self, client: Any) -> None:
        with self._lock:
            self._clients.pop(int(client.client_id), None)

    def clients(self) -> list[ClientView]:
        with self._lock:
            return list(self._clients.values())

    def draw(self, scene: ArmScene, channels: list[str], row: np.ndarray, label: str) -> None:
        v = dict(zip(channels, (float(x) for x in row), strict=False))
        scene.update(v.get("q1_rad", 0.0), v.get("q2_rad", 0.0),
                     v.get("k_link_n_per_m", self.params.k_link_max_n_per_m),
                     v.get("head_position_m", 0.0), v.get("contact_force_n", 0.0), label)

    # -- live ----------------------------------------------------------------------------
    def on_samples(self, run_id: int, channels: list[str], samples: np.ndarray,
                   sample_rate_hz: float, start_index: int) -> None:
        """Called by the run sink with each block; only the latest row is kept."""
        with self._lock:
            self._live = {"run_id": run_id, "channels": channels, "row": samples[-1].copy(),
                          "t": (start_index + samples.shape[0] - 1) / sample_rate_hz,
                          "received": time.monotonic(), "drawn": False}

    def _loop(self) -> None:
        period = 1.0 / FRAME_HZ
        deadline = time.monotonic()
        next_check = deadline + RECHECK_S
        while True:  # frames on a fixed 60 Hz grid, whatever drawing takes
            deadline += period
            if self._stop.wait(max(0.0, deadline - time.monotonic())):
                return
            if time.monotonic() - deadline > period:
                deadline = time.monotonic()  # fell behind: skip, do not burst
            with self._lock:
                live = self._live
                if live is None or live["drawn"]:
                    live = None
                else:
                    live["drawn"] = True
            views = [v for v in self.clients() if v.principal is not None]
            if live is not None:
                self.frames_sent += 1
            for view in views:
                try:
                    if live is not None:
                        view.draw_live(live, self.frames_sent)
                    view.tick(period)
                except Exception:  # a browser that just left: its handles are gone
                    log.debug("viewer client %s", view.client.client_id, exc_info=True)
            if live is not None:
                self.last_latency_s = time.monotonic() - live["received"]
            if time.monotonic() >= next_check:
                next_check = time.monotonic() + RECHECK_S
                for view in views:
                    assert view.principal is not None
                    if not self.token_valid(view.principal.token_id):
                        view.sign_out("your token was revoked; sign in again")

    def describe(self) -> dict[str, Any]:
        return {"nodes": self.scene.describe(), "clients": [v.describe() for v in self.clients()]}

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

        def request_share_url(self, verbose: bool = True) -> str | None:
            self.refused_share_requests += 1
            log.warning("refused a request to publish the 3D viewer through a share URL")
            return None

    return LabViserServer


def start_viewer(lab: Lab) -> Viewer | None:
    """Start viser on the configured host and port with the arm scene (None on failure)."""
    try:
        server = _server_class()(host=lab.settings.viewer_host, port=lab.settings.viewer_port,
                                 label="VSL Lab", verbose=False)
        server.gui.configure_theme(show_share_button=False)
    except Exception:  # the API must come up even if the viewer cannot
        log.exception("the 3D viewer could not start")
        return None

    def loader(run_id: int) -> tuple[dict[str, Any], np.ndarray, dict[str, np.ndarray]]:
        from vsl_lab.schemas import RunPublic
        from vsl_lab.services import runs

        with lab.factory() as session:
            run = RunPublic.model_validate(runs.get_run(session, run_id)).model_dump()
            t, data = runs.series(session, run_id, None, None, None, 1)
        return run, t, {k: v.astype(float) for k, v in data.items()}

    def token_valid(token_id: int) -> bool:
        from vsl_lab.db.models import ApiToken

        with lab.factory() as session:
            row = session.get(ApiToken, token_id)
            return row is not None and row.revoked_at is None

    tickets = TicketBook(lab.settings.viewer_ticket_ttl_s)
    viewer = Viewer(server, loader, tickets, token_valid)
    log.info("3D viewer on http://%s:%d", lab.settings.viewer_host, server.get_port())
    return viewer
