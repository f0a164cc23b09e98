"""The impact's geometry for the 3D view: where the head stands, the contact point, the arrow.

The impact model (:mod:`vsl._impact_kernel`) is planar: the head moves by x_h along the tangent
t̂ = (−sin θ_h, cos θ_h) of the tip's path at the contact angle θ_h, and the tip
P = c ê(q1) + d ê(q1 + q2) (c = r_p + (1−γ)L, d = γL) penetrates it by

    δ = P · t̂ − x_h.

So the head's surface is the plane P · t̂ = x_h; the view draws it as a sphere touching that
plane at the contact point S = (P · r̂) r̂ + x_h t̂ (the tip's foot on the plane: at contact,
the tip itself, less δ), centred one head radius beyond it. θ_h is not a channel, but every
sample gives it: the recorded penetration and x_h fix P · t̂ (:func:`head_angle_rad`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from vsl.params import RigParams

ARROW_M_AT_1N = 0.05
"""Force arrow length at 1 N [m]."""
ARROW_M_PER_DECADE = 0.05
"""Force arrow length added per tenfold force above 1 N [m] (10 N: 0.10 m, 100 N: 0.15 m)."""
ARROW_SCALE = ("force arrow: 5 cm at 1 N, +5 cm per tenfold force (10 N: 10 cm, 100 N: 15 cm; "
               "below 1 N 5 cm × F/1 N)")


def arm_lengths(params: RigParams) -> tuple[float, float]:
    """(c, d) of the PRBM [m]: c = r_p + (1 − γ)L, d = γL."""
    d = params.prb_gamma * params.flexible_length_m
    return params.payload_radius_m + (1 - params.prb_gamma) * params.flexible_length_m, d


def tip_position(params: RigParams, q1: float, q2: float) -> np.ndarray:
    """P = c ê(q1) + d ê(q1 + q2) in the arm's plane (z = 0) [m]."""
    c, d = arm_lengths(params)
    return np.array([c * math.cos(q1) + d * math.cos(q1 + q2),
                     c * math.sin(q1) + d * math.sin(q1 + q2), 0.0])


def head_angle_rad(params: RigParams, q1: float, q2: float, head_position_m: float,
                   penetration_m: float) -> float:
    """θ_h from one recorded sample: solve c sin(q1 − θ) + d sin(q1 + q2 − θ) = δ + x_h.

    With s = q1 − θ the left side is R sin(s + φ), R = |c + d e^{i q2}|, φ = arg(c + d e^{i q2}).
    """
    c, d = arm_lengths(params)
    re, im = c + d * math.cos(q2), d * math.sin(q2)
    radius, phi = math.hypot(re, im), math.atan2(im, re)
    s = math.asin(max(-1.0, min(1.0, (penetration_m + head_position_m) / radius))) - phi
    return q1 - s


class Contact(NamedTuple):
    """Where the head and the contact are drawn, in the arm's plane [m]."""

    tip: np.ndarray
    """The true tip P (deflection not exaggerated)."""
    surface: np.ndarray
    """S: the contact point on the head's surface (the tip's foot on the contact plane)."""
    centre: np.ndarray
    """The skull's centre, one head radius beyond S along t̂."""
    tangent: np.ndarray
    """t̂: the direction of the tip's path at θ_h, and of the force on the head."""


def contact(params: RigParams, theta_h: float, q1: float, q2: float, head_position_m: float,
            head_radius_m: float) -> Contact:
    radial = np.array([math.cos(theta_h), math.sin(theta_h), 0.0])
    tangent = np.array([-math.sin(theta_h), math.cos(theta_h), 0.0])
    tip = tip_position(params, q1, q2)
    surface = float(tip @ radial) * radial + head_position_m * tangent
    return Contact(tip, surface, surface + head_radius_m * tangent, tangent)


def arrow_length_m(force_n: float) -> float:
    """The force arrow's length [m]: logarithmic above 1 N (see ``ARROW_SCALE``)."""
    if force_n <= 0.0:
        return 0.0
    if force_n < 1.0:
        return ARROW_M_AT_1N * force_n
    return ARROW_M_AT_1N + ARROW_M_PER_DECADE * math.log10(force_n)


def force_from_arrow_m(length_m: float) -> float:
    """The inverse of :func:`arrow_length_m` [N] (to read a force off a drawn arrow)."""
    if length_m <= ARROW_M_AT_1N:
        return length_m / ARROW_M_AT_1N
    return float(10 ** ((length_m - ARROW_M_AT_1N) / ARROW_M_PER_DECADE))


def arrow(c: Contact, force_n: float) -> np.ndarray:
    """The arrow's (tail, head) [m]: it ends at S and points along t̂ (the force on the head),
    so it stands outside the skull, on the arm's side."""
    return np.array([c.surface - arrow_length_m(force_n) * c.tangent, c.surface])
