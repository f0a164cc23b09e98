"""The interlock with an identified contact law: it predicts impacts of that covering with it
as well as with the default law, so the law can tighten the interlock, never loosen it.

Oracle: the core's own impact simulation of the same spec under each law (its peak force
against the rig's bound), not numbers copied from the interlock.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from vsl.contact import ContactLaw
from vsl.impact import simulate_impact
from vsl.twin import RigModel
from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RigLimits
from vsl_lab.services.validation import NOMINAL, ActiveModel, check_spec
from vsl_lab.specs import ImpactSpec, to_core

SOFT = ActiveModel(None, RigModel(contacts={"rigid": ContactLaw(1e5, 1.5, 0.45)}))
STIFF = ActiveModel(3, RigModel(contacts={"rigid": ContactLaw(1e9, 1.5, 0.45)}))
SPEC = ImpactSpec(link_mode="CSL", covering="rigid", impact_speed_m_s=0.5, record_s=0.05)


def _peak(spec: ImpactSpec, law: ContactLaw | None) -> float:
    core = to_core(spec)
    return simulate_impact(replace(core, contact=law)).metrics.peak_force_n  # type: ignore[arg-type]


@pytest.mark.safety
def test_a_stiffer_identified_law_refuses_what_the_default_law_accepts() -> None:
    bound = RigLimits().max_contact_force_n
    assert _peak(SPEC, None) < bound < _peak(SPEC, STIFF.model.contacts["rigid"])  # type: ignore[union-attr]
    check_spec(SPEC, RigLimits(), 1000.0, model=NOMINAL)
    with pytest.raises(Invalid) as refused:
        check_spec(SPEC, RigLimits(), 1000.0, model=STIFF)
    assert refused.value.errors[0]["path"] == "impact_speed_m_s"
    assert "calibration 3; identified contact law(s): rigid" in refused.value.message
    # another covering is predicted with its own default law
    check_spec(SPEC.model_copy(update={"covering": "foam", "force_threshold_n": 2.0}),
               RigLimits(), 1000.0, model=STIFF)


@pytest.mark.safety
def test_a_softer_identified_law_does_not_let_a_hard_impact_through() -> None:
    limits = RigLimits(max_contact_force_n=80.0)
    assert _peak(SPEC, SOFT.model.contacts["rigid"]) < 80.0 < _peak(SPEC, None)  # type: ignore[union-attr]
    for model in (NOMINAL, SOFT):
        with pytest.raises(Invalid) as refused:
            check_spec(SPEC, limits, 1000.0, model=model)
        assert refused.value.errors[0]["path"] == "impact_speed_m_s"
        assert "the rig's nominal model" in refused.value.message  # the default law's verdict
