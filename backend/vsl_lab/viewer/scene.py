"""The arm and dummy head as viser scene nodes, drawn from the PRBM geometry.

An ``ArmScene`` draws into one scope: the server's (what every connecting browser receives
before it is authorised: the arm at rest, no run data) or one client's (its nodes shadow the
server's for that browser only). It keeps its own record of the nodes it created.

The link's deflection q2 is drawn ×``exaggeration`` (a label on the link says the factor).
Without a head the hub angle is drawn as recorded and the tip moves by the exaggerated
deflection. With a head (an impact) the tip is drawn where it truly is, so that it touches the
head when the model says it does, and the bend is exaggerated behind it (the hub is turned
back by the difference); the head, the contact point and the force are at true scale
(:mod:`vsl_lab.viewer.head`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vsl.params import RigParams
from vsl_lab.viewer.head import arm_lengths, arrow, contact

HEAD_RADIUS_M = 0.09
BEAM_OFFSET_M = 0.012
FLOOR_Z_M = -0.2
"""The ground plane, below the arm's plane (z = 0) [m]; the hub's post and the neck stand on it."""
DEFAULT_EXAGGERATION = 20.0


def _quat_z(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2))


def _disc_facing(theta: float) -> tuple[float, float, float, float]:
    """A cylinder's axis (z) turned onto t̂ = (−sin θ, cos θ, 0): about x by −90° (z → y),
    then about z by θ (y → t̂)."""
    cz, sz = math.cos(theta / 2), math.sin(theta / 2)
    cx, sx = math.cos(-math.pi / 4), math.sin(-math.pi / 4)
    return (cz * cx, cz * sx, sz * sx, sz * cx)  # q_z(θ) ⊗ q_x(−π/2)


def stiffness_color(k_link: float, params: RigParams) -> tuple[int, int, int]:
    """Blue at K_min, red at K_max (log scale)."""
    lo, hi = math.log(params.k_link_min_n_per_m), math.log(params.k_link_max_n_per_m)
    x = min(1.0, max(0.0, (math.log(max(k_link, 1.0)) - lo) / (hi - lo)))
    return (int(40 + 215 * x), int(90 * (1 - abs(2 * x - 1))), int(255 * (1 - x)))


def exaggeration_text(factor: float) -> str:
    return f"deflection ×{factor:g}"


def camera_aim(points: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at point) [m] that frame ``points``: from above, outside their
    centre and behind the arm's motion (the arm turns towards +q1), so that the head stands
    beyond the tip and the force arrow between them, at a distance that fits their spread in a
    60° field of view."""
    pts = np.array(points, dtype=float)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    centre[2] = 0.25 * FLOOR_Z_M  # a little below the arm's plane: the posts show
    spread = max(0.25, float(np.max(np.linalg.norm(pts[:, :2] - centre[:2], axis=1))))
    outward = centre[:2] / n if (n := float(np.linalg.norm(centre[:2]))) > 0.05 else (
        np.array([0.0, -1.0]))
    behind = np.array([outward[1], -outward[0]])  # −t̂: where the arm comes from (q1 grows)
    horizontal = 0.45 * outward + 0.55 * behind
    direction = np.array([horizontal[0], horizontal[1], 0.75])
    direction /= np.linalg.norm(direction)
    return centre + 1.9 * spread * direction, centre


class ArmScene:
    """Scene nodes of the arm and head, updated from (q1, q2, K_L, head state, force).

    ``target`` is a ``viser.ViserServer`` or a ``viser.ClientHandle``: anything with a public
    ``scene`` and ``atomic()``.
    """

    def __init__(self, target: Any, params: RigParams | None = None, label: str = "") -> None:
        self.target = target
        self.p = params or RigParams()
        self.exaggeration = DEFAULT_EXAGGERATION
        self.nodes: dict[str, Any] = {}
        p = self.p
        gl, rest = p.prb_gamma * p.flexible_length_m, (1 - p.prb_gamma) * p.flexible_length_m
        self.seg_len = {"seg1": rest / 2, "flex": gl, "seg3": rest / 2}
        self._add("add_grid", "/ground", width=1.0, height=1.0, cell_size=0.05,
                  section_size=0.25, position=(0, 0, FLOOR_Z_M))
        self._add("add_cylinder", "/arm/post", radius=0.015, height=-FLOOR_Z_M - 0.025,
                  color=(70, 70, 80), position=(0, 0, 0.5 * (FLOOR_Z_M - 0.025)))
        self.hub = self._add("add_cylinder", "/arm/hub", radius=0.035, height=0.05,
                             color=(90, 90, 100))
        self.clamp = self._add("add_box", "/arm/clamp", dimensions=(p.hub_radius_m, 0.03, 0.04),
                               color=(120, 120, 130))
        self.beams: dict[str, Any] = {}
        for side in ("a", "b"):
            for seg, length in self.seg_len.items():
                color = (200, 200, 200) if seg != "flex" else (60, 60, 255)
                self.beams[f"{seg}_{side}"] = self._add(
                    "add_box", f"/arm/{seg}_{side}", dimensions=(length, 0.02, 0.004),
                    color=color)
        self.dz = {"a": BEAM_OFFSET_M, "b": -BEAM_OFFSET_M}
        self.payload = self._add("add_icosphere", "/arm/payload", radius=0.02,
                                 color=(230, 170, 40))
        self.exag_label = self._add("add_label", "/arm/exaggeration",
                                    exaggeration_text(self.exaggeration), anchor="bottom-center")
        neck_h = -FLOOR_Z_M - HEAD_RADIUS_M
        self.neck = self._add("add_cylinder", "/head/neck", radius=0.015, height=neck_h,
                              color=(150, 150, 150), visible=False)
        self.base = self._add("add_box", "/head/base", dimensions=(0.12, 0.12, 0.02),
                              color=(110, 110, 110), visible=False)
        self.head = self._add("add_icosphere", "/head/skull", radius=HEAD_RADIUS_M,
                              color=(220, 190, 170), visible=False, opacity=0.85)
        # a red disc on the skull's surface, wider than the payload's ball that touches it
        self.contact = self._add("add_cylinder", "/head/contact", radius=0.032, height=0.004,
                                 color=(255, 0, 0), visible=False)
        self.force = self._add("add_arrows", "/head/force", points=np.zeros((1, 2, 3)),
                               colors=(230, 20, 20), shaft_radius=0.005, head_radius=0.012,
                               head_length=0.025, visible=False)
        self.force_label = self._add("add_label", "/head/force_label", "", visible=False,
                                     anchor="bottom-center")
        self.label = self._add("add_label", "/label", label, position=(0.0, 0.0, 0.12),
                               anchor="bottom-center")
        self.head_angle: float | None = None
        self.arrow_points: np.ndarray | None = None
        self.force_n = 0.0
        self.update(0.0, 0.0, p.k_link_max_n_per_m, label=label)

    def _add(self, method: str, name: str, *args: Any, **kwargs: Any) -> Any:
        handle = getattr(self.target.scene, method)(name, *args, **kwargs)
        self.nodes[name] = handle
        return handle

    def describe(self) -> list[dict[str, Any]]:
        """Every node this scene created: name, visible, position [m] (labels: their text;
        the force arrow: its tail and head [m] and the force it stands for [N])."""
        out = []
        for name, h in sorted(self.nodes.items()):
            node: dict[str, Any] = {"name": name, "visible": bool(h.visible),
                                    "position": [float(x) for x in h.position]}
            if hasattr(h, "text"):
                node["text"] = str(h.text)
            if h is self.force and self.arrow_points is not None:
                node["points"] = [[float(x) for x in pt] for pt in self.arrow_points]
                node["force_n"] = self.force_n
            out.append(node)
        return out

    def remove(self) -> None:
        for handle in self.nodes.values():
            handle.remove()
        self.nodes.clear()

    def set_exaggeration(self, factor: float) -> None:
        self.exaggeration = factor
        self.exag_label.text = exaggeration_text(factor)

    def show_head(self, angle_rad: float | None) -> None:
        """Stand the head where the tip meets it at hub angle ``angle_rad`` (None hides it)."""
        self.head_angle = angle_rad
        for node in (self.neck, self.head, self.base):
            node.visible = angle_rad is not None
        if angle_rad is None:
            self.contact.visible = self.force.visible = self.force_label.visible = False
            self.arrow_points, self.force_n = None, 0.0
        else:
            self.update(angle_rad, 0.0, self.p.k_link_max_n_per_m)

    def aim(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera (position, look-at) framing the arm, and the head if it is shown."""
        pts = [np.zeros(3), np.array(self.payload.position, dtype=float)]
        reach = self.p.total_length_m
        if self.head_angle is None:  # the whole circle the arm can sweep
            pts += [np.array([reach, reach, 0.0]), np.array([-0.3 * reach, -0.3 * reach, 0.0])]
        else:
            pts.append(np.array(self.head.position, dtype=float))
        return camera_aim(pts)

    def _arm_angles(self, q1: float, q2: float) -> tuple[float, float]:
        """The drawn (hub angle, bend): the bend exaggerated, and with a head the tip kept
        where it truly is (the hub turned back by the difference)."""
        q2d = q2 * self.exaggeration
        if self.head_angle is None:
            return q1, q2d
        c, d = arm_lengths(self.p)
        true = math.atan2(d * math.sin(q2), c + d * math.cos(q2))
        drawn = math.atan2(d * math.sin(q2d), c + d * math.cos(q2d))
        return q1 + true - drawn, q2d

    def update(self, q1: float, q2: float, k_link: float, head_x_m: float = 0.0,
               force_n: float = 0.0, label: str | None = None) -> None:
        p = self.p
        q1d, q2d = self._arm_angles(q1, q2)
        e1 = np.array([math.cos(q1d), math.sin(q1d), 0.0])
        e12 = np.array([math.cos(q1d + q2d), math.sin(q1d + q2d), 0.0])
        r0 = p.hub_radius_m
        p1 = (r0 + self.seg_len["seg1"]) * e1
        p2 = p1 + self.seg_len["flex"] * e12
        p3 = p2 + self.seg_len["seg3"] * e1
        with self.target.atomic():
            self.hub.wxyz = _quat_z(q1d)
            self.clamp.position, self.clamp.wxyz = tuple(0.5 * r0 * e1), _quat_z(q1d)
            color = stiffness_color(k_link, p)
            for side, dz in self.dz.items():
                off = np.array([0.0, 0.0, dz])
                for seg, (a, b, ang) in {"seg1": (r0 * e1, p1, q1d),
                                         "flex": (p1, p2, q1d + q2d),
                                         "seg3": (p2, p3, q1d)}.items():
                    node = self.beams[f"{seg}_{side}"]
                    node.position, node.wxyz = tuple(0.5 * (a + b) + off), _quat_z(ang)
                    if seg == "flex":
                        node.color = color
            self.payload.position = tuple(p3)
            self.exag_label.position = tuple(0.5 * (p1 + p2) + np.array([0.0, 0.0, 0.03]))
            if self.head_angle is not None:
                self._update_head(q1, q2, head_x_m, force_n)
            if label is not None:
                self.label.text = label

    def _update_head(self, q1: float, q2: float, head_x_m: float, force_n: float) -> None:
        assert self.head_angle is not None
        geo = contact(self.p, self.head_angle, q1, q2, head_x_m, HEAD_RADIUS_M)
        self.head.position = tuple(geo.centre)
        self.neck.position = tuple(geo.centre + np.array(
            [0.0, 0.0, -HEAD_RADIUS_M + 0.5 * (FLOOR_Z_M + HEAD_RADIUS_M)]))
        self.base.position = (float(geo.centre[0]), float(geo.centre[1]), FLOOR_Z_M + 0.01)
        touching = force_n > 0.0
        self.contact.visible = self.force.visible = self.force_label.visible = touching
        self.force_n = force_n if touching else 0.0
        if touching:
            self.contact.position = tuple(geo.surface)
            self.contact.wxyz = _disc_facing(self.head_angle)
            self.arrow_points = arrow(geo, force_n)
            self.force.points = self.arrow_points[None, :, :]
            self.force_label.position = tuple(self.arrow_points[0] + np.array([0, 0, 0.02]))
            self.force_label.text = f"F = {force_n:.3g} N"
        else:
            self.arrow_points = None

