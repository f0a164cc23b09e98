"""Head injury criterion and the safe speed it implies (paper §3.4.1, eqs. 58–62).

- :func:`hic`: HIC of a sampled resultant head acceleration (eq. 58), exact over every pair of
  sample instants within the window, trapezoidal integral.
- :func:`cfc_filter`: SAE J211/1 channel-frequency-class filter (CFC 1000 for head acceleration).
- :func:`hic15_mass_spring_mass`: the closed form (59) for an undamped mass-spring-mass impact.
- :func:`effective_mass` (60), :func:`max_safe_speed` (62) and :func:`joint_velocity_limit`,
  which turns the tip speed limit into the planner's VC; :class:`SafetyModel` bundles them
  with parameters fitted to the impact simulation.

The ISO/TS 15066 alternative (power and force limiting) is in :mod:`vsl.iso15066`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import ArrayLike

from vsl._hic_kernel import hic_search
from vsl._validate import InvalidParameter, check_finite, check_positive, finite_array
from vsl.model import mass_matrix
from vsl.params import RigParams

G_PAPER = 9.8
"""Gravity used by the paper to express head acceleration in g [m/s²] (§3.4.1)."""
HIC15_CONSTANT_PAPER = 0.00433
"""The constant of eq. (59) as printed."""


@dataclass(frozen=True)
class HICResult:
    """HIC value [-] and the window [t1_s, t2_s] that attains it [s]."""

    value: float
    t1_s: float
    t2_s: float

    @property
    def window_s(self) -> float:
        return self.t2_s - self.t1_s


def hic(accel_g: ArrayLike, sample_rate_hz: float, max_window_s: float = 0.015) -> HICResult:
    """HIC (eq. 58) of a resultant head acceleration sampled uniformly.

    Parameters
    ----------
    accel_g : array_like, shape (n,)
        Resultant head acceleration in units of g, n ≥ 2. Windows whose mean is not positive
        count as 0.
    sample_rate_hz : float
        Sampling rate [Hz].
    max_window_s : float
        Δt_max [s]: 0.015 for HIC15; it may not exceed the record's duration.

    Returns
    -------
    HICResult
        The maximum over all pairs of sample instants t1 < t2 with t2 − t1 ≤ max_window_s.
    """
    a = finite_array("accel_g", accel_g)
    if a.ndim != 1 or a.size < 2:
        raise InvalidParameter(
            "accel_g", f"accel_g must be a 1-D signal of at least 2 samples, got shape {a.shape}")
    fs = check_positive("sample_rate_hz", sample_rate_hz)
    window = check_positive("max_window_s", max_window_s)
    duration = (a.size - 1) / fs
    if window > duration * (1 + 1e-12):
        raise InvalidParameter(
            "max_window_s", f"max_window_s ({window} s) is longer than the record ({duration} s); "
                         "pad the record or shorten the window")
    w = math.floor(window * fs * (1 + 1e-12))
    value, i, j = hic_search(np.ascontiguousarray(a), 1.0 / fs, w)
    return HICResult(float(value), i / fs, j / fs)


def cfc_filter(signal_in: ArrayLike, sample_rate_hz: float, cfc: float = 1000.0) -> np.ndarray:
    """SAE J211/1 (Appendix C) phaseless 4-pole Butterworth filter of channel class ``cfc``.

    A 2-pole digital filter run forward and backward; CFC 1000 is the class for head
    acceleration in HIC. Needs ``sample_rate_hz`` > 4.155 × ``cfc`` (J211 recommends ≥ 10 ×).
    """
    x = finite_array("signal_in", signal_in)
    if x.ndim != 1 or x.size < 16:
        raise InvalidParameter(
            "signal_in", f"signal_in must be 1-D with at least 16 samples, got shape {x.shape}")
    fs = check_positive("sample_rate_hz", sample_rate_hz)
    c = check_positive("cfc", cfc)
    wd = 2 * math.pi * c * 2.0775
    half = wd / (2 * fs)
    if half >= math.pi / 2:
        raise InvalidParameter(
            "sample_rate_hz", f"sample_rate_hz must exceed {4.155 * c:.0f} Hz for CFC {c:g}, "
                         f"got {fs:g}")
    wa = math.tan(half)
    den = 1 + math.sqrt(2) * wa + wa * wa
    a0 = wa * wa / den
    b1 = -2 * (wa * wa - 1) / den
    b2 = (-1 + math.sqrt(2) * wa - wa * wa) / den
    # imported here: scipy.signal pulls in scipy.stats (~0.6 s), which every process that
    # imports the app (server, worker, CLI) would otherwise pay at start
    from scipy import signal

    return np.asarray(signal.filtfilt([a0, 2 * a0, a0], [1.0, -b1, -b2], x, padtype="odd"))


@cache
def _half_sine_window_x() -> float:
    """x with tan x = 5x/3 in (0.5, 1.5): the best HIC window of a half-sine pulse (scipy's
    brentq, imported here: scipy.optimize costs every process 0.2 s to import)."""
    from scipy import optimize

    return float(optimize.brentq(lambda x: math.tan(x) - 5 * x / 3, 0.5, 1.5))


@cache
def mass_spring_mass_constant(g_m_s2: float = G_PAPER) -> float:
    """The exact constant of eq. (59) for gravity ``g_m_s2`` (0.0043327 for 9.8 m/s²).

    An undamped contact spring K_C between masses M_H and M_R at relative speed v gives the head
    a half-sine pulse of peak A = v√(K_C μ)/(M_H g) and duration T = π√(μ/K_C),
    μ = M_H M_R/(M_H + M_R). Its best HIC window is centred, of width 2Tx/π with tan x = 5x/3,
    so HIC = A^2.5 (2T/π) x^−1.5 sin(x)^2.5 = 2 x^−1.5 sin(x)^2.5 / g^2.5 ·
    (K_C/M_H)^¾ (M_R/(M_H + M_R))^{7/4} v^{5/2}.
    """
    g = check_positive("g_m_s2", g_m_s2)
    x = _half_sine_window_x()
    return 2 * x**-1.5 * math.sin(x) ** 2.5 / g**2.5


def _check_masses(**kwargs: float) -> None:
    for name, value in kwargs.items():
        check_positive(name, value)


def hic15_mass_spring_mass(
    contact_stiffness_n_per_m: float,
    head_mass_kg: float,
    robot_mass_kg: float,
    speed_m_s: float,
    constant: float = HIC15_CONSTANT_PAPER,
) -> float:
    """HIC15 of a mass-spring-mass impact, eq. (59) (valid while the pulse's best window ≤ 15 ms).

    HIC15 = c (K_C/M_H)^¾ (M_R/(M_H + M_R))^{7/4} v^{5/2}, c = 0.00433 by default.
    """
    _check_masses(contact_stiffness_n_per_m=contact_stiffness_n_per_m, head_mass_kg=head_mass_kg,
                  robot_mass_kg=robot_mass_kg)
    v = check_positive("speed_m_s", speed_m_s, allow_zero=True)
    check_positive("constant", constant)
    mh, mr = head_mass_kg, robot_mass_kg
    return float(constant * (contact_stiffness_n_per_m / mh) ** 0.75
                 * (mr / (mh + mr)) ** 1.75 * v**2.5)  # eq. (59)


def effective_mass(
    k_link_n_per_m: ArrayLike, m_end_kg: float, m_rot_kg: float, eta_n_per_m: float
) -> np.ndarray | float:
    """Effective robot mass in an impact, eq. (60): M_R = M_end + K_L/(K_L + η) M_rot [kg]."""
    k = finite_array("k_link_n_per_m", k_link_n_per_m)
    if np.any(k <= 0):
        raise InvalidParameter(
            "k_link_n_per_m", f"k_link_n_per_m must be > 0 N/m, got min {float(np.min(k))}")
    check_positive("m_end_kg", m_end_kg)
    check_positive("m_rot_kg", m_rot_kg, allow_zero=True)
    check_positive("eta_n_per_m", eta_n_per_m)
    out = m_end_kg + k / (k + eta_n_per_m) * m_rot_kg  # eq. (60)
    return float(out) if out.ndim == 0 else out


def max_safe_speed(
    hic_max: float,
    k_min_n_per_m: float,
    contact_stiffness_n_per_m: float,
    head_mass_kg: float,
    m_end_kg: float,
    m_rot_kg: float,
    eta_n_per_m: float,
    constant: float = HIC15_CONSTANT_PAPER,
) -> float:
    """Largest impact speed [m/s] whose HIC15 stays ≤ ``hic_max`` at stiffness K_min, eq. (62)."""
    h = check_positive("hic_max", hic_max)
    _check_masses(contact_stiffness_n_per_m=contact_stiffness_n_per_m, head_mass_kg=head_mass_kg)
    check_positive("constant", constant)
    mr = float(effective_mass(k_min_n_per_m, m_end_kg, m_rot_kg, eta_n_per_m))
    mh = head_mass_kg
    denom = constant * (contact_stiffness_n_per_m / mh) ** 0.75 * (mr / (mh + mr)) ** 1.75
    return float((h / denom) ** 0.4)  # eq. (62)


def joint_velocity_limit(v_max_m_s: float, radius_m: float) -> float:
    """The planner's VC [rad/s] for a tip-speed limit at contact radius ``radius_m`` [m].

    The paper's VC = 1 rad/s is 0.31 m/s at the 0.31 m tip (§4.3).
    """
    v = check_positive("v_max_m_s", v_max_m_s)
    r = check_positive("radius_m", radius_m)
    return v / r


def hic_of_half_sine(peak_g: float, duration_s: float, max_window_s: float = 0.015) -> float:
    """Closed-form HIC of a half-sine pulse A sin(πt/T), 0 ≤ t ≤ T (an oracle for :func:`hic`).

    The best window is centred, [T/2 − u, T/2 + u]; unconstrained, 2u = 2Tx/π with
    tan x = 5x/3 (HIC = 0.414646·A^2.5·T); when that is wider than the window, 2u = window.
    """
    a = check_finite("peak_g", peak_g)
    t = check_positive("duration_s", duration_s)
    w = check_positive("max_window_s", max_window_s)
    x = _half_sine_window_x()
    half = min(t * x / math.pi, w / 2)
    y = math.pi * half / t  # integral of the centred window: 2AT/π sin(y)
    area = 2 * a * t / math.pi * math.sin(y)
    return area**2.5 / (2 * half) ** 1.5


def tip_masses(params: RigParams) -> tuple[float, float]:
    """M_end and M_rot of eq. (60) at the tip [kg], from the PRBM.

    M_end moves with the PRB torsion q2 when the hub is held: M22 / (γL)². M_rot is the rest of
    the rigid arm's inertia reflected to the tip: M11(q2 = 0) / r_tip² − M_end.
    """
    m = mass_matrix(params, [0.0, 0.0])
    d = params.prb_gamma * params.flexible_length_m
    m_end = float(m[1, 1] / d**2)
    return m_end, float(m[0, 0] / params.total_length_m**2 - m_end)


@dataclass(frozen=True)
class SafetyModel:
    """The mass-spring-mass impact model of eqs. (59)–(62) for the rig and the dummy head.

    Defaults: the paper's rig (Table 1) against the head, bare (rigid) contact — the severe
    case. ``python experiments/02_impact_test.py --fit`` fits eq. (61) to the simulation's
    first-phase HIC over K_L = 165–3900 N/m at 0.5 m/s, with the calibrated contact laws of
    :data:`vsl.contact.CONTACTS` (themselves a calibration to the paper's qualitative
    findings, not a measurement):

    - K_C: the fit gives 1.16e5 N/m. The default 1.24e5 N/m (the fit with the former,
      approximate Hunt–Crossley damping) is kept because it is on the safe side: a stiffer
      contact predicts a higher HIC, so VC is ≈ 2 % lower than with the fit.
    - η is NOT identifiable from the rigid impact: the simulated HIC varies by only ≈ 1 %
      across K_L, so every η ≥ 7e4 N/m (up to 1e10 and beyond) fits within 1 %. It is a lower
      bound, not a value; 1.8e5 N/m lies in that range. Across it, VC at K_min = 140 N/m for
      HIC_max = 0.01 moves by < 0.05 % with this K_C (1.0432–1.0436 rad/s) and lies at
      1.064–1.069 rad/s with each η's own fitted K_C; the simulated impacts reach HIC15 = 0.01
      only at 1.113 rad/s (VSL) and 1.110 rad/s (CSL), so the default's 1.0435 rad/s, and the
      supervisor's trip 5 % above it, stay on the safe side whatever η is.
    - The foam cover is outside eq. (59)'s validity (a 45–60 ms pulse, whose best window would
      exceed 15 ms, and a contact no stiffer than the 1000 N/m neck), so no foam fit is given.

    The contact is Hertzian, so its HIC grows as v^2.8 rather than eq. (59)'s v^2.5: fitted at
    the top of the tested speeds, the model over-predicts HIC (errs on the safe side) below
    0.5 m/s.
    """

    head_mass_kg: float = 2.5
    """M_H [kg] (Table 1)."""
    contact_stiffness_n_per_m: float = 1.24e5
    """K_C of eq. (59) [N/m]: 7 % above the fit to the rigid impact, on the safe side (above)."""
    eta_n_per_m: float = 1.8e5
    """η of eq. (60) [N/m]: within the range η ≥ 7e4 N/m that fits the rigid impact (above);
    not identifiable, and the velocity limit does not depend on it within that range."""
    m_end_kg: float = 0.2133
    """M_end [kg]: :func:`tip_masses` of ``RigParams()``."""
    m_rot_kg: float = 0.0691
    """M_rot [kg]: :func:`tip_masses` of ``RigParams()``."""
    contact_radius_m: float = 0.31
    """Joint axis to the contact point [m] (the tip, Table 1's total length)."""

    def __post_init__(self) -> None:
        for name in ("head_mass_kg", "contact_stiffness_n_per_m", "eta_n_per_m", "m_end_kg",
                     "contact_radius_m"):
            check_positive(name, getattr(self, name))
        check_positive("m_rot_kg", self.m_rot_kg, allow_zero=True)

    def hic15(self, k_link_n_per_m: float, speed_m_s: float) -> float:
        """Predicted HIC15 of an impact at ``speed_m_s`` with link stiffness K_L, eq. (61)."""
        m_r = float(effective_mass(k_link_n_per_m, self.m_end_kg, self.m_rot_kg,
                                   self.eta_n_per_m))
        return hic15_mass_spring_mass(self.contact_stiffness_n_per_m, self.head_mass_kg, m_r,
                                      speed_m_s)

    def max_safe_speed_m_s(self, hic_max: float, k_min_n_per_m: float) -> float:
        """v_max(HIC_max, K_min) of eq. (62) [m/s]."""
        return max_safe_speed(hic_max, k_min_n_per_m, self.contact_stiffness_n_per_m,
                              self.head_mass_kg, self.m_end_kg, self.m_rot_kg, self.eta_n_per_m)

    @classmethod
    def for_rig(cls, params: RigParams) -> SafetyModel:
        """The model for a rig other than Table 1's (e.g. a calibrated one): its tip masses
        (:func:`tip_masses`) and contact radius; the head and contact as the defaults."""
        m_end, m_rot = tip_masses(params)
        return cls(m_end_kg=m_end, m_rot_kg=m_rot, contact_radius_m=params.total_length_m)

    def velocity_limit_rad_s(self, hic_max: float, k_min_n_per_m: float) -> float:
        """The planner's VC [rad/s] that keeps HIC15 ≤ ``hic_max`` (eq. 62 at the tip)."""
        return joint_velocity_limit(self.max_safe_speed_m_s(hic_max, k_min_n_per_m),
                                    self.contact_radius_m)
