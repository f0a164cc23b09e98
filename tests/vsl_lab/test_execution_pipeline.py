"""The one pipeline every item goes through (``services.execution``): the safety policy's
checks against eq. (62)'s closed form, and the cluster's executor refused by the same
interlock as the rig's."""

from __future__ import annotations

import pytest

from vsl.params import RigParams
from vsl.safety import SafetyModel
from vsl.stiffness import link_stiffness_from_pressure
from vsl_lab.rig.base import RigLimits
from vsl_lab.services.compute import RigContext, simulate_item
from vsl_lab.services.execution import Cleared, Refused, RunContext, SafetyPolicy, interlock
from vsl_lab.specs import MotionSpec

K0 = float(link_stiffness_from_pressure(0.0))


@pytest.mark.parametrize(("field", "kwargs"), [
    ("hic_max", {"hic_max": 0.0}), ("hic_max", {"hic_max": float("nan")}),
    ("speed_margin", {"speed_margin": 0.0}), ("speed_margin", {"speed_margin": 0.6})])
def test_a_policy_out_of_range_is_refused_naming_the_field(field, kwargs):
    with pytest.raises(ValueError, match=field):
        SafetyPolicy(**kwargs)


@pytest.mark.safety
@pytest.mark.parametrize("hic_max", [0.005, 0.01, 0.02])
def test_the_interlock_step_holds_eq62(hic_max):
    policy = SafetyPolicy(hic_max, 0.05, limits=RigLimits())
    limit = SafetyModel().velocity_limit_rad_s(hic_max, K0)  # eq. (62), the closed form
    cleared = interlock(RunContext(policy), MotionSpec(v_max_rad_s=round(0.5 * limit, 3)))
    assert isinstance(cleared, Cleared)
    assert cleared.limit.hub_rad_s == pytest.approx(limit)
    assert cleared.limit.margin == 0.05
    refused = interlock(RunContext(policy), MotionSpec(v_max_rad_s=round(1.2 * limit, 3)))
    assert isinstance(refused, Refused)
    assert refused.outcome.status == "failed"
    assert refused.outcome.error is not None
    assert refused.outcome.error.startswith("refused at start by the safety interlock")
    assert "v_max_rad_s" in refused.outcome.error


@pytest.mark.safety
def test_the_cluster_executor_is_behind_the_same_interlock():
    """A queued spec that the rules now refuse never reaches the cluster's simulated rig: it
    ends as the interlock step says, without samples."""
    policy = SafetyPolicy(0.01, limits=RigLimits())
    spec = MotionSpec(v_max_rad_s=round(1.2 * SafetyModel().velocity_limit_rad_s(0.01, K0), 3))
    expected = interlock(RunContext(policy), spec)
    assert isinstance(expected, Refused)
    got = simulate_item(RigContext(RunContext(policy), RigParams(), None),
                        spec.model_dump(mode="json"), "motion", 1)
    assert got.outcome == expected.outcome
    assert (got.channels, got.n_samples, got.samples) == ((), 0, None)
