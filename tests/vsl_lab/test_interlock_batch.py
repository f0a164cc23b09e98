"""The interlock's batch path (``validation.batch_errors``, ``check_specs`` on a process pool)
gives every spec the verdict the single-spec path (``check_spec``) gives it: the same field,
accepted or refused, for seeded random specs of every kind, inside and outside the limits."""

from __future__ import annotations

import random

import pytest

from vsl_lab.errors import Invalid
from vsl_lab.rig.base import RigLimits
from vsl_lab.services import validation
from vsl_lab.services.interlock_pool import interlock_executor
from vsl_lab.specs import ExcitationSpec, ImpactSpec, MotionSpec

LIMITS, HIC_MAX = RigLimits(), 0.01


def _random_spec(rng: random.Random) -> MotionSpec | ImpactSpec:
    """A spec that may pass, or fail any one check: VC near and past eq. (62)'s limit, fast
    or forceful impacts, soft thresholds, unstable gains, long runs."""
    seed = rng.randrange(2**31)
    gains = rng.choice([{}, {}, {"slow_manifold": "paper"}, {"kp": rng.uniform(50, 400)}])
    kind = rng.choice(["motion", "motion", "motion", "impact", "impact", "excitation"])
    if kind == "motion":
        return MotionSpec(
            controller=rng.choice(["PD", "PDESO", "PDESODF"]),
            v_max_rad_s=rng.choice([rng.uniform(0.2, 1.1), rng.uniform(0.95, 1.05),
                                     rng.uniform(1e-3, 2e-3)]),
            a_max_rad_s2=rng.uniform(2, 45), target_angle_rad=rng.uniform(-3, 3),
            stiffness_mode=rng.choice(["scheduled", "constant"]),
            k_constant_n_per_m=rng.uniform(150, 3900), settle_s=rng.uniform(0, 1),
            gains=gains, imperfections={"coulomb_friction_nm": rng.uniform(0, 0.2)}, seed=seed)
    if kind == "impact":
        return ImpactSpec(
            impact_speed_m_s=rng.choice([rng.uniform(0.05, 1.0), rng.uniform(0.25, 0.45)]),
            link_mode=rng.choice(["VSL", "CSL"]),
            covering=rng.choice(["rigid", "foam"]),
            force_threshold_n=rng.choice([rng.uniform(5, 60), rng.uniform(300, 1000)]),
            detection_delay_s=rng.choice([0.0005, rng.uniform(0, 0.02)]),
            controller=rng.choice(["PD", "PDESO", "PDESODF"]), gains=gains,
            record_s=rng.uniform(0.05, 0.3), seed=seed)
    return ExcitationSpec(v_max_rad_s=rng.uniform(0.3, 1.2), multisine_s=rng.uniform(0.5, 2),
                          stiffness_levels_n_per_m=[rng.uniform(150, 3900)], moves_rad=[0.5],
                          gains=gains, seed=seed)


def _single(spec: MotionSpec | ImpactSpec, i: int, simulate: bool = True) -> str | None:
    """The refused field of ``check_spec`` (None: accepted)."""
    try:
        validation.check_spec(spec, LIMITS, HIC_MAX, prefix=f"items.{i}.", simulate=simulate)
    except Invalid as exc:
        return exc.errors[0]["path"]
    return None


@pytest.mark.safety
def test_the_batch_path_refuses_exactly_what_the_single_path_refuses():
    rng = random.Random(2008)
    specs = [_random_spec(rng) for _ in range(50)]
    # at the edge: a closed-loop peak a few per cent above or below the limit
    specs += [ImpactSpec(impact_speed_m_s=rng.uniform(0.3, 0.45), seed=rng.randrange(2**31))
              for _ in range(6)]
    specs += [MotionSpec(v_max_rad_s=rng.uniform(0.97, 1.04), seed=rng.randrange(2**31))
              for _ in range(4)]
    specs.append(specs[3])  # a repeat is predicted once, and answered twice
    expected = [_single(spec, i) for i, spec in enumerate(specs)]
    assert 10 <= sum(e is None for e in expected) <= 50  # both verdicts are well represented
    with interlock_executor(2) as pool:
        got = validation.batch_errors(specs, LIMITS, HIC_MAX, executor=pool)
    assert [e[0]["path"] if e else None for e in got] == expected
    assert len({e[0]["path"].split(".", 2)[2] for e in got if e}) >= 3  # several fields


@pytest.mark.safety
def test_a_batch_checked_on_a_pool_fails_on_its_first_refused_item():
    """As one after another: the first item the cheap checks refuse, else the first item
    the interlock refuses."""
    rng = random.Random(7)
    specs = [_random_spec(rng) for _ in range(24)]
    cheap = [_single(spec, i, simulate=False) for i, spec in enumerate(specs)]
    verdicts = [_single(spec, i) for i, spec in enumerate(specs)]
    first = next(v for v in cheap + verdicts if v is not None)
    with interlock_executor(2) as pool, pytest.raises(Invalid) as refused:
        validation.check_specs(specs, LIMITS, HIC_MAX, batch=True, executor=pool)
    assert refused.value.errors[0]["path"] == first
