"""The API's spec models take their defaults from the core and report the core's field."""

from __future__ import annotations

import pytest

from vsl import ImpactExperiment, InvalidParameter, MotionExperiment
from vsl.control import ControllerGains
from vsl.sim import Imperfections
from vsl_lab.errors import Invalid
from vsl_lab.specs import ImpactSpec, MotionSpec, to_core


def test_default_specs_are_the_cores_defaults() -> None:
    assert to_core(MotionSpec()) == MotionExperiment()
    assert to_core(ImpactSpec()) == ImpactExperiment()


@pytest.mark.parametrize("spec, path", [
    (MotionSpec(k_min_n_per_m=5000.0), "k_max_n_per_m"),
    (ImpactSpec(k_min_n_per_m=5000.0), "k_max_n_per_m"),
])
def test_core_errors_name_the_field(spec: MotionSpec | ImpactSpec, path: str) -> None:
    with pytest.raises(Invalid) as info:
        to_core(spec)
    assert [e["path"] for e in info.value.errors] == [path]


@pytest.mark.parametrize("build, name", [
    (lambda: ControllerGains(kp=-1.0), "kp"),
    (lambda: ControllerGains(eso_gains=(1.0, 2.0)), "eso_gains"),
    (lambda: Imperfections(encoder_counts_per_rev=-3), "encoder_counts_per_rev"),
    (lambda: MotionExperiment(settle_s=1e9), "settle_s"),
])
def test_the_core_raises_a_typed_error_with_the_name(build, name: str) -> None:
    with pytest.raises(InvalidParameter) as info:
        build()
    assert info.value.name == name
    assert isinstance(info.value, ValueError)  # callers catching ValueError still work
