"""Red team, issue 14: identify on a near-singular set of names.

Oracle: the truth the runs were simulated with (here the nominal rig, which is also where the
fit starts), through the lead's own ``excite`` helper (three PD excitation runs, noisy sensors).

DEFECT, fixed (correctness, medium): fitting link_inertia_kg_m2, payload_inertia_kg_m2, hub_radius_m
and payload_mass_kg together, no name is reported not identifiable (the null-space test only
flags singular values below 1e-6 of the largest), yet the standard errors are 30 to 37 000 %
of the estimates, and the returned model moves payload_inertia_kg_m2 from the true 1.6e-5 to
3.1e-5 (+92 %) although the fit *started at the truth*. An activated calibration would hand
that to the interlock and the twin. A name whose standard error exceeds its own value is not
determined by the runs and should be reported as such (and keep its starting value), or the
threshold should be a condition number the noise can resolve.
"""

from __future__ import annotations

from tests.vsl.test_identify import IMP, NOMINAL, excite
from vsl.identify import identify

NAMES = ("link_inertia_kg_m2", "payload_inertia_kg_m2", "hub_radius_m", "payload_mass_kg")


def test_names_the_runs_cannot_resolve_are_not_returned_as_estimates() -> None:
    """Was a defect: payload_inertia_kg_m2 comes back at +92 % with stderr 0.006 (value 1.6e-5),
    payload_mass_kg with stderr 0.16 kg (value 0.08), none flagged."""
    runs = excite(NOMINAL, IMP, (300.0, 1200.0, 3900.0), seed=12)
    res = identify(runs, fit=NAMES, params=NOMINAL, imperfections=IMP)
    truth = {"link_inertia_kg_m2": NOMINAL.link_inertia,
             "payload_inertia_kg_m2": NOMINAL.payload_inertia_kg_m2,
             "hub_radius_m": NOMINAL.hub_radius_m, "payload_mass_kg": NOMINAL.payload_mass_kg}
    vacuous = {n: (res.estimates[n], res.stderr[n]) for n in res.estimates
               if res.stderr[n] > abs(res.estimates[n])}
    assert not vacuous, f"estimates with stderr above their value, not flagged: {vacuous}"
    for n, (est, value) in ((n, (res.estimates[n], truth[n])) for n in res.estimates):
        assert abs(est - value) < 0.05 * value, (n, est, value)
