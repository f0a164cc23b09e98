"""The interlock's fast path gives every spec the verdict its old path gave (the field and the
whole message, numbers included): seeded random specs of every kind, refused for every reason
the interlock has, on the nominal and on a calibrated model, against
``interlock_reference`` (the old inversion of eq. 18 and the old ``_interlock``, verbatim)."""

from __future__ import annotations

import random
from dataclasses import replace

import pytest

import vsl.experiment
from tests.vsl.eq18_reference import old_pressure_from_link_stiffness
from tests.vsl_lab.interlock_reference import old_verdict
from vsl.params import RigParams
from vsl.twin import RigModel
from vsl_lab.rig.base import RigLimits
from vsl_lab.services import interlock_prediction, validation
from vsl_lab.services.validation import NOMINAL, ActiveModel
from vsl_lab.specs import ExcitationSpec, ImpactSpec, MotionSpec

pytestmark = pytest.mark.safety

LIMITS, HIC_MAX = RigLimits(), 0.01
CALIBRATED = ActiveModel(7, RigModel(
    params=replace(RigParams(), payload_mass_kg=RigParams().payload_mass_kg * 1.3),
    imperfections={"coulomb_friction_nm": 0.05}))


def _random_spec(rng: random.Random) -> MotionSpec | ImpactSpec:
    """A spec that may pass or fail any one check of the interlock."""
    seed = rng.randrange(2**31)
    gains = rng.choice([{}, {}, {}, {"slow_manifold": "paper"}, {"kp": rng.uniform(50, 400)}])
    imps = rng.choice([{}, {"coulomb_friction_nm": rng.uniform(0, 0.2)},
                       {"pressure_lag_s": rng.choice([0.0, rng.uniform(0.001, 0.2)])}])
    kind = rng.choice(["motion", "motion", "impact", "impact", "impact", "excitation"])
    if kind == "motion":
        return MotionSpec(
            controller=rng.choice(["PD", "PDESO", "PDESODF"]),
            v_max_rad_s=rng.choice([rng.uniform(0.2, 1.0), rng.uniform(0.97, 1.04)]),
            a_max_rad_s2=rng.choice([1.0, rng.uniform(2, 45)]),
            j_max_rad_s3=rng.choice([1.0, rng.uniform(1, 100)]),
            target_angle_rad=rng.uniform(-3, 3),
            stiffness_mode=rng.choice(["scheduled", "constant"]),
            k_constant_n_per_m=rng.uniform(150, 3900), settle_s=rng.uniform(0, 1),
            gains=gains, imperfections=imps, seed=seed)
    if kind == "impact":
        return ImpactSpec(
            impact_speed_m_s=rng.choice([rng.uniform(0.05, 0.3), rng.uniform(0.3, 0.45)]),
            link_mode=rng.choice(["VSL", "CSL"]), covering=rng.choice(["rigid", "foam"]),
            force_threshold_n=rng.choice([5.0, rng.uniform(5, 60), rng.uniform(300, 1000)]),
            detection_delay_s=rng.choice([0.001, rng.uniform(0, 0.02)]),
            controller=rng.choice(["PDESODF", "PDESODF", "PD", "PDESO"]), gains=gains,
            imperfections=imps, record_s=rng.uniform(0.05, 0.3), seed=seed)
    return ExcitationSpec(v_max_rad_s=rng.uniform(0.3, 1.0), multisine_s=rng.uniform(0.5, 1.5),
                          stiffness_levels_n_per_m=[rng.uniform(200, 3900)], moves_rad=[0.5],
                          gains=gains, imperfections=imps, seed=seed)


CHOSEN: list[MotionSpec | ImpactSpec] = [
    MotionSpec(gains={"slow_manifold": "paper"}),                     # unstable at K_max
    MotionSpec(v_max_rad_s=1.04),                                     # overshoots: slower
    MotionSpec(v_max_rad_s=1.03, gains={"kp": 300.0}),                # the gains' doing
    MotionSpec(v_max_rad_s=1.02, imperfections={"coulomb_friction_nm": 0.2}),
    MotionSpec(v_max_rad_s=1.03, imperfections={"nominal_inertia_scale": 2.0}),
    ImpactSpec(force_threshold_n=1000),                               # never reached
    ImpactSpec(covering="foam", force_threshold_n=7.0),
    ImpactSpec(detection_delay_s=0.05),                               # crossed too late
    ImpactSpec(impact_speed_m_s=1.0),                                 # force above the bound
    ImpactSpec(impact_speed_m_s=0.45, link_mode="CSL"),
    ImpactSpec(imperfections={"pressure_lag_s": 0.0}),                # no lag: no sharing
    ImpactSpec(contact={"stiffness": 1e10, "exponent": 1, "restitution": 0.05}),
    ImpactSpec(contact={"stiffness": 1.0, "exponent": 3, "restitution": 1.0}),  # a feather
    ImpactSpec(link_mode="CSL", seed=3),
    ImpactSpec(),
]


def _fast(spec: MotionSpec | ImpactSpec, model: ActiveModel) -> tuple[str, str] | None:
    limit = validation.speed_limit_for(spec, LIMITS, HIC_MAX, model=model).hub_rad_s
    return validation.interlock(spec, limit, model,
                                max_contact_force_n=LIMITS.max_contact_force_n)


def _old(spec: MotionSpec | ImpactSpec, model: ActiveModel,
         monkeypatch: pytest.MonkeyPatch) -> tuple[str, str] | None:
    limit = validation.speed_limit_for(spec, LIMITS, HIC_MAX, model=model).hub_rad_s
    with monkeypatch.context() as m:
        m.setattr(vsl.experiment, "pressure_from_link_stiffness",
                  old_pressure_from_link_stiffness)
        return old_verdict(spec, limit, model, LIMITS.max_contact_force_n)


def test_the_fast_path_gives_every_spec_its_old_verdict(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = random.Random(2020)
    specs = CHOSEN + [_random_spec(rng) for _ in range(40)]
    interlock_prediction._interlock.cache_clear()
    fast = [_fast(spec, NOMINAL) for spec in specs]
    old = [_old(spec, NOMINAL, monkeypatch) for spec in specs]
    for i, (f, o) in enumerate(zip(fast, old, strict=True)):
        assert f == o, (i, specs[i], f, o)
    fields = {v[0] for v in old if v is not None}
    assert {"gains", "v_max_rad_s", "force_threshold_n", "detection_delay_s",
            "impact_speed_m_s", "imperfections"} <= fields, fields
    assert 10 <= sum(v is None for v in old) <= len(specs) - 10, old


def test_on_a_calibrated_model_too(monkeypatch: pytest.MonkeyPatch) -> None:
    """The calibrated model's prediction runs its impacts' approaches twice (its controller is
    the nominal rig's), the nominal model's second prediction once: both as before."""
    rng = random.Random(88)
    specs = [CHOSEN[1], CHOSEN[4], CHOSEN[8], CHOSEN[9], CHOSEN[12]] + \
        [_random_spec(rng) for _ in range(12)]
    interlock_prediction._interlock.cache_clear()
    fast = [_fast(spec, CALIBRATED) for spec in specs]
    old = [_old(spec, CALIBRATED, monkeypatch) for spec in specs]
    for i, (f, o) in enumerate(zip(fast, old, strict=True)):
        assert f == o, (i, specs[i], f, o)
    assert any(v is None for v in old) and any(v is not None for v in old)
