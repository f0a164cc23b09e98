"""The 3D view (viser): the arm drawn from the PRBM geometry, the dummy head, live and replay.

It is a display. It binds to 127.0.0.1 unless configured, holds no database session (stored
runs come through a loader function the lab gives it), and offers no control that moves the rig:
its only inputs are the replay's run, time slider, play/pause and the deflection exaggeration.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from vsl.params import RigParams

if TYPE_CHECKING:
    from vsl_lab.lab import Lab

log = logging.getLogger(__name__)
Loader = Callable[[int], tuple[dict[str, Any], np.ndarray, dict[str, np.ndarray]]]
"""run id → (run as a dict, t [s], channels)."""
FRAME_HZ = 60.0
HEAD_RADIUS_M = 0.09
BEAM_OFFSET_M = 0.012


def _quat_z(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


def stiffness_color(k_link: float, params: RigParams) -> tuple[int, int, int]:
    """Blue at K_min, red at K_max (log scale)."""
    lo, hi = math.log(params.k_link_min_n_per_m), math.log(params.k_link_max_n_per_m)
    x = min(1.0, max(0.0, (math.log(max(k_link, 1.0)) - lo) / (hi - lo)))
    return (int(40 + 215 * x), int(90 * (1 - abs(2 * x - 1))), int(255 * (1 - x)))


class ArmScene:
    """Scene nodes of the arm and head, updated from (q1, q2, K_L, head state, force)."""

    def __init__(self, server: Any, params: RigParams | None = None) -> None:
        self.server = server
        self.p = params or RigParams()
        self.exaggeration = 20.0
        p, sc = self.p, server.scene
        gl, rest = p.prb_gamma * p.flexible_length_m, (1 - p.prb_gamma) * p.flexible_length_m
        self.seg_len = {"seg1": rest / 2, "flex": gl, "seg3": rest / 2}
        sc.add_grid("/ground", width=1.2, height=1.2, cell_size=0.1, position=(0, 0, -0.05))
        self.hub = sc.add_cylinder("/arm/hub", radius=0.035, height=0.05, color=(90, 90, 100))
        self.clamp = sc.add_box("/arm/clamp", dimensions=(p.hub_radius_m, 0.03, 0.04),
                                color=(120, 120, 130))
        self.beams: dict[str, Any] = {}
        for side in ("a", "b"):
            for seg, length in self.seg_len.items():
                color = (200, 200, 200) if seg != "flex" else (60, 60, 255)
                self.beams[f"{seg}_{side}"] = sc.add_box(
                    f"/arm/{seg}_{side}", dimensions=(length, 0.02, 0.004), color=color)
        self.dz = {"a": BEAM_OFFSET_M, "b": -BEAM_OFFSET_M}
        self.payload = sc.add_icosphere("/arm/payload", radius=0.02, color=(230, 170, 40))
        self.neck = sc.add_cylinder("/head/neck", radius=0.015, height=0.12,
                                    color=(150, 150, 150), visible=False)
        self.head = sc.add_icosphere("/head/skull", radius=HEAD_RADIUS_M, color=(220, 190, 170),
                                     visible=False)
        self.contact = sc.add_icosphere("/head/contact", radius=0.008, color=(255, 0, 0),
                                        visible=False)
        self.force = sc.add_arrows("/head/force", points=np.zeros((1, 2, 3)),
                                   colors=(255, 40, 40), shaft_radius=0.004, head_radius=0.01,
                                   head_length=0.02, visible=False)
        self.label = sc.add_label("/label", "", position=(-0.3, 0.35, 0.0))
        try:  # look at the arm from above and in front
            server.initial_camera.position = (0.15, -0.55, 0.55)
            server.initial_camera.look_at = (0.1, 0.1, 0.0)
        except AttributeError:  # older viser
            pass
        self.head_angle: float | None = None
        self.update(0.0, 0.0, p.k_link_max_n_per_m)

    def show_head(self, angle_rad: float | None) -> None:
        """Place the head where the tip meets it at ``angle_rad`` (None hides it)."""
        self.head_angle = angle_rad
        for node in (self.neck, self.head):
            node.visible = angle_rad is not None

    def update(self, q1: float, q2: float, k_link: float, head_x_m: float = 0.0,
               force_n: float = 0.0, label: str = "") -> None:
        p = self.p
        q2d = q2 * self.exaggeration
        e1 = np.array([math.cos(q1), math.sin(q1), 0.0])
        e12 = np.array([math.cos(q1 + q2d), math.sin(q1 + q2d), 0.0])
        r0 = p.hub_radius_m
        p1 = (r0 + self.seg_len["seg1"]) * e1
        p2 = p1 + self.seg_len["flex"] * e12
        p3 = p2 + self.seg_len["seg3"] * e1
        with self.server.atomic():
            self.hub.wxyz = _quat_z(q1)
            self.clamp.position, self.clamp.wxyz = tuple(0.5 * r0 * e1), _quat_z(q1)
            color = stiffness_color(k_link, p)
            for side, dz in self.dz.items():
                off = np.array([0.0, 0.0, dz])
                for seg, (a, b, ang) in {"seg1": (r0 * e1, p1, q1), "flex": (p1, p2, q1 + q2d),
                                         "seg3": (p2, p3, q1)}.items():
                    node = self.beams[f"{seg}_{side}"]
                    node.position, node.wxyz = tuple(0.5 * (a + b) + off), _quat_z(ang)
                    if seg == "flex":
                        node.color = color
            self.payload.position = tuple(p3)
            if self.head_angle is not None:
                th = self.head_angle
                radial = np.array([math.cos(th), math.sin(th), 0.0])
                tangent = np.array([-math.sin(th), math.cos(th), 0.0])
                surface = p.total_length_m * radial + head_x_m * tangent
                centre = surface + HEAD_RADIUS_M * tangent
                self.head.position = tuple(centre)
                self.neck.position = tuple(centre + np.array([0.0, 0.0, -0.1]))
                touching = force_n > 0.0
                self.contact.visible = self.force.visible = touching
                if touching:
                    self.contact.position = tuple(surface)
                    length = min(0.15, 0.002 * force_n)
                    self.force.points = np.array([[surface, surface + length * tangent]])
            self.label.text = label


class Viewer:
    """The viser server with the arm scene, a live feed and a replay panel."""

    def __init__(self, server: Any, loader: Loader, params: RigParams | None = None) -> None:
        self.server = server
        self.loader = loader
        self.scene = ArmScene(server, params)
        self._live: dict[str, Any] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.frames_sent = 0
        self.last_latency_s: float | None = None
        self._replay: tuple[dict[str, Any], np.ndarray, dict[str, np.ndarray]] | None = None
        self._playing = False
        gui = server.gui
        with gui.add_folder("Replay"):
            self.run_id = gui.add_number("run id", initial_value=0, min=0, step=1)
            self.load = gui.add_button("Load run")
            self.slider = gui.add_slider("time [s]", min=0.0, max=1.0, step=0.001,
                                         initial_value=0.0)
            self.play = gui.add_button("Play / pause")
        self.exag = gui.add_slider("deflection × ", min=1.0, max=200.0, step=1.0,
                                   initial_value=self.scene.exaggeration)
        self.status = gui.add_markdown("Live: waiting for a run")
        self.plots: list[Any] = []
        self.load.on_click(lambda _: self.load_run(int(self.run_id.value)))
        self.play.on_click(lambda _: self._toggle())
        self.slider.on_update(lambda _: self._show_replay(float(self.slider.value)))
        self.exag.on_update(lambda _: setattr(self.scene, "exaggeration", float(self.exag.value)))
        self._thread = threading.Thread(target=self._loop, name="vsl-lab-viewer", daemon=True)
        self._thread.start()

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
            if live is not None:
                self._draw(live["channels"], live["row"], f"run {live['run_id']} (live) "
                           f"t = {live['t']:.2f} s")
                self.last_latency_s = time.monotonic() - live["received"]
                self.frames_sent += 1
                if self.frames_sent % 30 == 1:
                    self.status.content = f"Live: run {live['run_id']}"
            elif self._playing and self._replay is not None:
                t = float(self.slider.value) + period
                if t >= self.slider.max:
                    t, self._playing = float(self.slider.max), False
                self.slider.value = t

    def _draw(self, channels: list[str], row: np.ndarray, label: str) -> None:
        v = dict(zip(channels, (float(x) for x in row), strict=False))
        self.scene.update(v.get("q1_rad", 0.0), v.get("q2_rad", 0.0),
                          v.get("k_link_n_per_m", self.scene.p.k_link_max_n_per_m),
                          v.get("head_position_m", 0.0), v.get("contact_force_n", 0.0), label)

    # -- replay --------------------------------------------------------------------------
    def load_run(self, run_id: int) -> bool:
        try:
            run, t, data = self.loader(run_id)
        except Exception as exc:  # an unknown id, say: show it, do not raise
            self.status.content = f"Replay: cannot load run {run_id}: {exc}"
            return False
        self._replay = (run, t, data)
        self._playing = False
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
        self._show_replay(float(t[0]))
        return True

    def _plots(self, run: dict[str, Any], t: np.ndarray, data: dict[str, np.ndarray]) -> None:
        for handle in self.plots:
            handle.remove()
        self.plots = []
        gui = self.server.gui
        step = max(1, len(t) // 2000)
        if "tip_deflection_m" in data:
            psi = run.get("tip_deflection_rms_mm")
            title = "tip deflection [mm]" + (f", ψ = {psi:.3f} mm" if psi else "")
            self.plots.append(gui.add_uplot(
                data=(t[::step], data["tip_deflection_m"][::step] * 1e3),
                series=({"label": "t [s]"}, {"label": "δ_t [mm]", "stroke": "blue"}),
                title=title, aspect=2.0))
        if "head_accel_m_s2" in data:
            hic15 = run.get("hic15")
            title = "head acceleration [g]" + (f", HIC15 = {hic15:.3g}" if hic15 else "")
            self.plots.append(gui.add_uplot(
                data=(t[::step], np.abs(data["head_accel_m_s2"][::step]) / 9.8),
                series=({"label": "t [s]"}, {"label": "a [g]", "stroke": "red"}),
                title=title, aspect=2.0))

    def _show_replay(self, t_s: float) -> None:
        if self._replay is None:
            return
        _, t, data = self._replay
        i = int(np.clip(np.searchsorted(t, t_s), 0, len(t) - 1))
        channels = list(data)
        row = np.array([data[c][i] for c in channels])
        self._draw(channels, row, f"replay t = {t[i]:.3f} s")

    def _toggle(self) -> None:
        self._playing = not self._playing

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.server.stop()


def start_viewer(lab: Lab) -> Viewer | None:
    """Start viser on the configured host and port with the arm scene (None on failure)."""
    try:
        import viser

        server = viser.ViserServer(host=lab.settings.viewer_host, port=lab.settings.viewer_port,
                                   label="VSL Lab", verbose=False)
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

    viewer = Viewer(server, loader)
    log.info("3D viewer on http://%s:%d", lab.settings.viewer_host, server.get_port())
    return viewer
