"""One browser's connection to the 3D view: signed out (a ticket field) or signed in (its own
scene, live view and replay controls).

The replay's clock is a :class:`vsl_lab.viewer.replay.Replay`; the GUI (time slider, ±1 sample,
play/pause, speed) and the API (``POST /api/v1/viewer/replay``) both move it, and
``GET /api/v1/viewer/replay`` reads it, so the dashboard's plots can follow the 3D view.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from vsl.params import RigParams
from vsl_lab.services.auth import Principal
from vsl_lab.services.tickets import (
    TICKET_LENGTH,
    TICKET_PREFIX,
    TicketBook,
    TicketRefused,
    ticket_tag,
)
from vsl_lab.viewer.head import ARROW_SCALE, head_angle_rad
from vsl_lab.viewer.replay import SPEED_MAX, SPEED_MIN, Replay
from vsl_lab.viewer.scene import ArmScene

Loader = Callable[[int], tuple[dict[str, Any], np.ndarray, dict[str, np.ndarray]]]
"""run id → (run as a dict, t [s], channels)."""
TokenCheck = Callable[[int], bool]
"""token id → whether the token is still valid (not revoked)."""

SIGN_IN = ("This view shows runs only to someone the lab's API has authorised. Press "
           "**Open in 3D** on a run's page of the dashboard (it opens this view signed in), "
           "or copy the ticket on the dashboard's **3D view** page and paste it here.")
URL_REFUSED = ("The ticket in this view's address was refused: {reason}. A reload or a "
               "reconnect needs a new one: press **Open in 3D** on the dashboard again.")
SPEED_PRESETS = {"1/1000": 0.001, "1/100": 0.01, "1/10": 0.1, "1/2": 0.5, "1": 1.0, "2": 2.0}
MAX_DRAWN_BEND_RAD = 0.35
"""The largest bend drawn (20°): a run's exaggeration is lowered to keep within it."""
LIVE_IMPACT_Q2_RAD = 0.07
"""The bend a live impact is assumed to reach (the run is not known ahead): 0.046 rad for a
rigid covering at 0.4 m/s."""
FAST_RUN_NOTE = ("Runs that are not paced in real time finish in milliseconds, too fast to "
                 "watch live: each one is replayed here as soon as it ends.")


def head_angle_of(channels: dict[str, float], scene: ArmScene) -> float | None:
    """θ_h of an impact sample (None for a motion run, which has no head)."""
    if "penetration_m" not in channels or "head_position_m" not in channels:
        return None
    return head_angle_rad(scene.p, channels.get("q1_rad", 0.0), channels.get("q2_rad", 0.0),
                          channels["head_position_m"], channels["penetration_m"])


class ViewerHub(Protocol):
    """What a browser's connection uses of the viewer that holds it
    (:class:`vsl_lab.viewer.server.Viewer`); owned here, so this module needs no import of it."""

    tickets: TicketBook
    token_valid: TokenCheck
    params: RigParams
    loader: Loader

    def signed_in(self, view: ClientView) -> None: ...

    def draw(self, scene: ArmScene, v: dict[str, float], label: str) -> None: ...

    def changed(self) -> None: ...


class ClientView:
    """One browser's connection: signed out (ticket field) or signed in (its own scene)."""

    def __init__(self, viewer: ViewerHub, client: Any) -> None:
        self.viewer, self.client = viewer, client
        self.principal: Principal | None = None
        self.scene: ArmScene | None = None
        self.replay: Replay | None = None
        self.plots: list[Any] = []
        self.lock = threading.RLock()
        self._gui: list[Any] = []
        self._tried = ""
        self.live_run_id: int | None = None
        self.live_frames = 0
        self.live_stats: dict[str, Any] = {}
        """What the live frames of the latest live run showed (for GET /viewer/scene)."""
        self.aim: tuple[list[float], list[float]] | None = None
        self.ticket_tag: str | None = None
        """The public name of the ticket that signed this browser in (``ticket_tag``)."""
        self._show_sign_in("")

    @property
    def replay_run_id(self) -> int | None:
        return self.replay.run_id if self.replay is not None else None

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

    def redeem(self, secret: str, from_url: bool = False) -> bool:
        """Sign in with a ticket (typed, or from the websocket's address: ``from_url``)."""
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
                why = URL_REFUSED.format(reason=exc) if from_url else f"Refused: {exc}"
                self.note.content = f"{SIGN_IN}\n\n**{why}**"
                self.ticket.value = ""
                return False
            self.principal = principal
            self.ticket_tag = ticket_tag(secret)
            for handle in self._gui:
                handle.remove()
            self._build_controls()
        self.viewer.signed_in(self)
        self.viewer.changed()
        return True

    def sign_out(self, reason: str) -> None:
        with self.lock:
            if self.principal is None:
                return
            self.principal = None
            self.replay = None
            for handle in [*self.plots, *self._gui]:
                handle.remove()
            self.plots = []
            if self.scene is not None:
                self.scene.remove()  # the shared scene (arm at rest) shows again
                self.scene = None
            self._show_sign_in(reason)
        self.viewer.changed()

    def _build_controls(self) -> None:
        assert self.principal is not None
        gui = self.client.gui
        scene = ArmScene(self.client, self.viewer.params)
        folder = gui.add_folder("Replay")
        with folder:
            self.run_id = gui.add_number("run id", initial_value=0, min=0, step=1)
            self.load = gui.add_button("Load run")
            self.slider = gui.add_slider("time [s]", min=0.0, max=1.0, step=0.001,
                                         initial_value=0.0)
            self.steps = gui.add_button_group("step", ("−1 sample", "+1 sample"))
            self.play = gui.add_button("Play / pause")
            self.speed = gui.add_number("speed ×", initial_value=1.0, min=SPEED_MIN,
                                        max=SPEED_MAX, step=SPEED_MIN)
            self.presets = gui.add_button_group("speed", tuple(SPEED_PRESETS))
            self.clock = gui.add_markdown("No run loaded.")
        self.follow = gui.add_checkbox("follow live", initial_value=True)
        self.exag = gui.add_slider("deflection × ", min=1.0, max=200.0, step=1.0,
                                   initial_value=scene.exaggeration)
        self.status = gui.add_markdown(f"Signed in as {self.principal.name} "
                                       f"({self.principal.role}). Live: waiting for a run")
        self.legend = gui.add_markdown(f"{FAST_RUN_NOTE}\n\nThe link's deflection is drawn "
                                       f"×N (the slider); {ARROW_SCALE}.")
        self._gui = [folder, self.follow, self.exag, self.status, self.legend]
        self.load.on_click(lambda _: self.load_run(int(self.run_id.value)))
        self.play.on_click(lambda _: self.set_playing(None))
        self.slider.on_update(self._slid)
        self.steps.on_click(lambda e: self.step(-1 if e.target.value.startswith("−") else 1))
        self.speed.on_update(self._speed_typed)
        self.presets.on_click(lambda e: self.set_speed(SPEED_PRESETS[str(e.target.value)]))
        self.exag.on_update(lambda _: self._set_exaggeration(float(self.exag.value)))
        self.scene = scene  # last: a scene means the controls are all there
        self._frame()

    def _frame(self) -> None:
        """Aim this browser's camera at the arm (and the head, if shown)."""
        if self.scene is None:
            return
        position, look_at = self.scene.aim()
        self.aim = ([float(x) for x in position], [float(x) for x in look_at])
        try:
            self.client.camera.position = tuple(position)
            self.client.camera.look_at = tuple(look_at)
        except (AssertionError, ValueError):  # the browser has not reported its camera yet
            pass

    def _fit_exaggeration(self, q2_max_rad: float) -> None:
        """Lower the exaggeration (never raise it) so that the largest bend drawn stays
        within ``MAX_DRAWN_BEND_RAD``."""
        assert self.scene is not None
        if q2_max_rad * self.scene.exaggeration > MAX_DRAWN_BEND_RAD:
            self.exag.value = float(max(1, math.floor(MAX_DRAWN_BEND_RAD / q2_max_rad)))

    def _set_exaggeration(self, value: float) -> None:
        with self.lock:
            if self.scene is not None:
                self.scene.set_exaggeration(value)
                self.show()

    # -- live ---------------------------------------------------------------------------
    def draw_live(self, live: dict[str, Any]) -> None:
        with self.lock:
            if self.scene is None or not self.follow.value:
                return
            if self.replay is not None and self.replay.run_id == live["run_id"]:
                return  # that run has ended and is replayed here already
            values = dict(zip(live["channels"], (float(x) for x in live["row"]), strict=False))
            if live["run_id"] != self.live_run_id:
                self.live_run_id, self.live_frames = live["run_id"], 0
                self.replay = None
                self._set_plots([])
                self.scene.show_head(head_angle_of(values, self.scene))
                if self.scene.head_angle is not None:  # an impact rings the link
                    self._fit_exaggeration(LIVE_IMPACT_Q2_RAD)
                self._frame()
                self.status.content = f"Live: run {live['run_id']}"
            self.live_frames += 1
            self.viewer.draw(self.scene, values,
                             f"run {live['run_id']} (live) t = {live['t']:.4f} s")
            stats = self.live_stats
            if stats.get("run_id") != live["run_id"]:
                stats.clear()
                stats.update(run_id=live["run_id"], frames=0, frames_with_head=0,
                             frames_with_contact=0, peak_force_n=0.0)
            stats["frames"] += 1
            stats["frames_with_head"] += int(bool(self.scene.head.visible))
            stats["frames_with_contact"] += int(bool(self.scene.contact.visible))
            stats["peak_force_n"] = max(stats["peak_force_n"], self.scene.force_n)

    def watched_live(self, run: dict[str, Any]) -> bool:
        """Whether this browser watched ``run`` live: it was paced in real time (a run that is
        not ends within a frame or two) and this browser drew it."""
        return (bool((run.get("spec") or {}).get("realtime")) and self.live_frames > 0
                and self.live_run_id == int(run["id"]))

    def tick(self, period: float) -> None:
        with self.lock:
            if self.replay is not None and self.scene is not None and self.replay.advance(period):
                self.show()

    # -- replay -------------------------------------------------------------------------
    def load_run(self, run_id: int) -> bool:
        """Load a stored run from the GUI (errors are shown, not raised)."""
        try:
            loaded = self.viewer.loader(run_id)
        except Exception as exc:  # an unknown id, say: show it, do not raise
            with self.lock:
                if self.principal is not None:
                    self.status.content = f"Replay: cannot load run {run_id}: {exc}"
            return False
        return self.open_replay(Replay(loaded[0], loaded[1], loaded[2],
                                       float(loaded[0]["sample_rate_hz"] or 1.0)))

    def open_replay(self, replay: Replay, note: str = "", follow: bool = False) -> bool:
        """Show ``replay``; ``follow``: keep following live (the next live run takes over)."""
        with self.lock:
            if self.principal is None or self.scene is None:
                return False
            if not self.viewer.token_valid(self.principal.token_id):
                self.sign_out("your token was revoked; sign in again")
                return False
            self.replay = replay
            self.follow.value = follow  # by default a loaded run stays on during a live run
            self.run_id.value = replay.run_id
            self.speed.value = replay.speed
            rate = replay.sample_rate_hz
            self.slider.min, self.slider.max = replay.t_first_s, replay.t_last_s
            self.slider.step = 1.0 / rate
            self.scene.show_head(self._head_angle(replay))
            if "q2_rad" in replay.data:
                self._fit_exaggeration(float(np.max(np.abs(replay.data["q2_rad"]))))
            self._frame()
            self._plots(replay)
            self.status.content = note or (f"Replay: run {replay.run_id} "
                                           f"({replay.run['kind']}), {replay.n} samples")
            self.show()
            return True

    def _head_angle(self, replay: Replay) -> float | None:
        if replay.run["kind"] != "impact" or self.scene is None:
            return None
        return head_angle_of({c: float(v[0]) for c, v in replay.data.items()}, self.scene)

    def set_state(self, replay: Replay | None, t_s: float | None, speed: float,
                  playing: bool, step: int = 0) -> None:
        """The API's replay command: ``replay`` (a newly loaded run) or the one shown;
        ``t_s`` None keeps the shown time (play, pause or a new speed where the view is);
        ``step``: then move by that many samples and pause."""
        with self.lock:
            if replay is not None and not self.open_replay(replay):
                return
            if self.replay is None:
                return
            self.replay.set_speed(speed)
            if t_s is not None:
                self.replay.seek(t_s)
            self.replay.play(playing)
            if step:
                self.replay.step(step)
            self.speed.value = speed
            self.show()

    def _slid(self, event: Any) -> None:
        if event.client is None:  # our own update of the slider, not the user's
            return
        with self.lock:
            if self.replay is not None:
                self.replay.seek(float(self.slider.value))
                self.show()

    def step(self, samples: int) -> None:
        with self.lock:
            if self.replay is not None:
                self.replay.step(samples)
                self.show()

    def set_playing(self, playing: bool | None) -> None:
        """Play, pause, or toggle (None)."""
        with self.lock:
            if self.replay is not None:
                self.replay.play(not self.replay.playing if playing is None else playing)
                self.show()

    def set_speed(self, speed: float) -> None:
        with self.lock:
            self.speed.value = speed
            if self.replay is not None:
                self.replay.set_speed(speed)
                self.show()

    def _speed_typed(self, event: Any) -> None:
        if event.client is not None:
            self.set_speed(min(SPEED_MAX, max(SPEED_MIN, float(self.speed.value))))

    def _set_plots(self, plots: list[Any]) -> None:
        for handle in self.plots:
            handle.remove()
        self.plots = plots

    def _plots(self, replay: Replay) -> None:
        run, t, data = replay.run, replay.t, replay.data
        gui = self.client.gui
        step = max(1, len(t) // 2000)
        plots = []
        x_axis = {"label": "t [s]"}  # on a numeric scale ("time": False): seconds, not dates
        scales = {"x": {"time": False}}
        if "tip_deflection_m" in data:
            psi = run.get("tip_deflection_rms_mm")
            title = "tip deflection [mm]" + (f", ψ = {psi:.3f} mm" if psi else "")
            plots.append(gui.add_uplot(
                data=(t[::step], data["tip_deflection_m"][::step] * 1e3),
                series=(x_axis, {"label": "δ_t [mm]", "stroke": "blue"}),
                title=title, aspect=2.0, scales=scales))
        if "head_accel_m_s2" in data:
            hic15 = run.get("hic15")
            title = "head acceleration [g]" + (f", HIC15 = {hic15:.3g}" if hic15 else "")
            plots.append(gui.add_uplot(
                data=(t[::step], np.abs(data["head_accel_m_s2"][::step]) / 9.8),
                series=(x_axis, {"label": "a [g]", "stroke": "red"}),
                title=title, aspect=2.0, scales=scales))
        if "contact_force_n" in data:
            plots.append(gui.add_uplot(
                data=(t[::step], data["contact_force_n"][::step]),
                series=(x_axis, {"label": "F [N]", "stroke": "darkred"}),
                title=f"contact force [N], peak {run.get('peak_force_n') or 0:.3g} N",
                aspect=2.0, scales=scales))
        self._set_plots(plots)

    def show(self) -> None:
        """Draw the replay's shown sample and its clock."""
        with self.lock:
            if self.replay is None or self.scene is None:
                return
            r = self.replay
            row = r.row()
            force = row.get("contact_force_n")
            contact = ("" if force is None else f" · contact F = {force:.3g} N" if force > 0
                       else " · no contact")
            self.slider.value = r.t_s
            self.clock.content = (
                f"t = {r.t_s:.6f} s · sample {r.sample_index} "
                f"({r.index + 1} of {r.n}, {r.sample_rate_hz:g} Hz) · speed ×{r.speed:g} · "
                + ("playing" if r.playing else "paused") + contact)
            self.viewer.draw(self.scene, row, f"run {r.run_id} replay t = {r.t_s:.6f} s")
        self.viewer.changed()

    def state(self) -> dict[str, Any]:
        """The replay's state as ``GET /api/v1/viewer/replay`` reports it."""
        with self.lock:
            base = {"client_id": int(self.client.client_id), "run_id": None, "t_s": 0.0,
                    "speed": float(self.speed.value) if self.scene is not None else 1.0,
                    "playing": False, "duration_s": None, "ticket_tag": self.ticket_tag,
                    "contact_force_n": None}
            if self.replay is None:
                return base
            force = self.replay.data.get("contact_force_n")
            return base | self.replay.state() | {
                "contact_force_n": float(force[self.replay.index]) if force is not None else None}

    def describe(self) -> dict[str, Any]:
        with self.lock:
            return {"client_id": int(self.client.client_id),
                    "authorised": self.principal is not None,
                    "replay_run_id": self.replay_run_id,
                    "camera": ({"position": self.aim[0], "look_at": self.aim[1]}
                               if self.aim is not None else None),
                    "live": dict(self.live_stats) or None,
                    "nodes": self.scene.describe() if self.scene is not None else []}
