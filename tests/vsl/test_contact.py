"""The Hunt–Crossley laws deliver the restitution they promise (issue 11, part 1).

The oracle is an independent integration (scipy's adaptive RK45 with an event at separation)
of a free mass striking F = k δ^n (1 + λ δ̇), not the project's impact kernel.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vsl.contact import CONTACTS, ContactLaw, hunt_crossley_alpha


def measured_restitution(law: ContactLaw, mass_kg: float, speed_m_s: float) -> float:
    lam = law.damping_factor(speed_m_s)

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        x, v = y
        force = law.stiffness * x**law.exponent * (1 + lam * v) if x > 0 else 0.0
        return [v, -max(force, 0.0) / mass_kg]

    def separated(_t: float, y: np.ndarray) -> float:
        return y[0]

    separated.terminal, separated.direction = True, -1  # type: ignore[attr-defined]
    # the contact lasts about π √(m/k_eff); integrate well past it
    k_eff = law.stiffness * (mass_kg * speed_m_s**2 / law.stiffness) ** (
        (law.exponent - 1) / (law.exponent + 1))
    t_end = 20 * math.pi * math.sqrt(mass_kg / k_eff)
    sol = solve_ivp(rhs, (0.0, t_end), [1e-12, speed_m_s], events=separated, rtol=1e-10,
                    atol=1e-14, max_step=t_end / 2000)
    assert sol.status == 1, "the mass never left the contact"
    return float(-sol.y_events[0][0][1] / speed_m_s)


@pytest.mark.parametrize("exponent, stiffness", [(1.0, 3000.0), (1.5, 8.0e6)])
@pytest.mark.parametrize("e", [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95])
def test_free_mass_rebounds_with_the_nominal_restitution(e: float, exponent: float,
                                                         stiffness: float) -> None:
    law = ContactLaw(stiffness, exponent, e)
    for mass, speed in ((0.3, 0.31), (2.5, 0.1)):
        assert measured_restitution(law, mass, speed) == pytest.approx(e, rel=0.01)


@pytest.mark.parametrize("covering", sorted(CONTACTS))
def test_the_lab_laws_keep_their_promise(covering: str) -> None:
    law = CONTACTS[covering]
    assert measured_restitution(law, 0.3, 0.31) == pytest.approx(law.restitution, rel=0.01)


def test_alpha_tends_to_the_small_damping_approximation() -> None:
    for e in (0.99, 0.999, 0.9999):
        assert hunt_crossley_alpha(e) == pytest.approx(1.5 * (1 - e), rel=2 * (1 - e))
    assert hunt_crossley_alpha(1.0) == 0.0
    # far from e = 1 the approximation under-damps: at e = 0.6 the exact α is 62 % larger
    assert hunt_crossley_alpha(0.6) > 1.6 * 1.5 * 0.4


def test_alpha_is_monotone_and_finite() -> None:
    es = np.linspace(0.05, 0.999, 200)
    alphas = np.array([hunt_crossley_alpha(float(e)) for e in es])
    assert np.all(np.isfinite(alphas)) and np.all(np.diff(alphas) < 0)
    assert np.all(alphas * es < 1.0)  # the force never turns negative during restitution
