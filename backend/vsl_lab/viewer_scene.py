"""The arm and dummy head as viser scene nodes, drawn from the PRBM geometry.

An ``ArmScene`` draws into one scope: the server's (what every connecting browser receives
before it is authorised: the arm at rest, no run data) or one client's (its nodes shadow the
server's for that browser only). It keeps its own record of the nodes it created.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vsl.params import RigParams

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
    """Scene nodes of the arm and head, updated from (q1, q2, K_L, head state, force).

    ``target`` is a ``viser.ViserServer`` or a ``viser.ClientHandle``: anything with a public
    ``scene`` and ``atomic()``.
    """

    def __init__(self, target: Any, params: RigParams | None = None, label: str = "") -> None:
        self.target = target
        self.p = params or RigParams()
        self.exaggeration = 20.0
        self.nodes: dict[str, Any] = {}
        p = self.p
        gl, rest = p.prb_gamma * p.flexible_length_m, (1 - p.prb_gamma) * p.flexible_length_m
        self.seg_len = {"seg1": rest / 2, "flex": gl, "seg3": rest / 2}
        self._add("add_grid", "/ground", width=1.2, height=1.2, cell_size=0.1,
                  position=(0, 0, -0.05))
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
        self.neck = self._add("add_cylinder", "/head/neck", radius=0.015, height=0.12,
                              color=(150, 150, 150), visible=False)
        self.head = self._add("add_icosphere", "/head/skull", radius=HEAD_RADIUS_M,
                              color=(220, 190, 170), visible=False)
        self.contact = self._add("add_icosphere", "/head/contact", radius=0.008,
                                 color=(255, 0, 0), visible=False)
        self.force = self._add("add_arrows", "/head/force", points=np.zeros((1, 2, 3)),
                               colors=(255, 40, 40), shaft_radius=0.004, head_radius=0.01,
                               head_length=0.02, visible=False)
        self.label = self._add("add_label", "/label", label, position=(-0.3, 0.35, 0.0))
        self.head_angle: float | None = None
        self.update(0.0, 0.0, p.k_link_max_n_per_m, label=label)

    def _add(self, method: str, name: str, *args: Any, **kwargs: Any) -> Any:
        handle = getattr(self.target.scene, method)(name, *args, **kwargs)
        self.nodes[name] = handle
        return handle

    def describe(self) -> list[dict[str, Any]]:
        """Every node this scene created: name, visible, position [m]."""
        return [{"name": name, "visible": bool(h.visible),
                 "position": [float(x) for x in h.position]}
                for name, h in sorted(self.nodes.items())]

    def remove(self) -> None:
        for handle in self.nodes.values():
            handle.remove()
        self.nodes.clear()

    def show_head(self, angle_rad: float | None) -> None:
        """Place the head where the tip meets it at ``angle_rad`` (None hides it)."""
        self.head_angle = angle_rad
        for node in (self.neck, self.head):
            node.visible = angle_rad is not None
        if angle_rad is None:
            self.contact.visible = self.force.visible = False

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
        with self.target.atomic():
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
