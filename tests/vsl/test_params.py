"""RigParams: the paper's Table 1 values, derived geometry, validation messages."""

import math
from dataclasses import fields

import pytest

from vsl.params import RigParams


def test_defaults_are_table_1():
    p = RigParams()
    assert p.motor_inertia_kg_m2 == 0.00227
    assert p.link_mass_kg == 0.2
    assert p.payload_mass_kg == 0.08
    assert p.flexible_length_m == 0.22
    assert p.total_length_m == 0.31
    assert (p.k_link_min_n_per_m, p.k_link_max_n_per_m) == (140.0, 3900.0)


def test_payload_radius_closes_the_total_length():
    p = RigParams()
    assert p.payload_radius_m + p.flexible_length_m == pytest.approx(p.total_length_m)


def test_softest_natural_frequency_is_the_papers_6_65_hz():
    # §4.1: ω = √(K_L/m_p) with K_L = 140 N/m, m_p = 0.08 kg
    # √(140/0.08) = 41.83 rad/s = 6.658 Hz, which the paper truncates to 6.65 Hz
    assert RigParams().natural_frequency_softest_hz == pytest.approx(6.65, abs=0.01)


def test_slender_rod_link_inertia():
    p = RigParams()
    seg = p.prb_gamma * p.flexible_length_m
    assert p.link_inertia == pytest.approx(p.link_mass_kg * seg**2 / 12)
    assert RigParams(link_inertia_kg_m2=1e-4).link_inertia == 1e-4


def test_every_field_has_a_docstring_with_a_unit_or_reason():
    import inspect

    src = inspect.getsource(RigParams)
    for f in fields(RigParams):
        after = src.split(f"    {f.name}:")[1]
        doc = after.split('"""')[1]
        assert "[" in doc or "Assumption" in doc, f.name


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("payload_mass_kg", -0.1, "payload_mass_kg must be > 0"),
        ("link_mass_kg", math.nan, "link_mass_kg must be finite"),
        ("prb_gamma", 1.5, "prb_gamma must be in (0.0, 1.0]"),
        ("k_link_min_n_per_m", 0.0, "k_link_min_n_per_m must be > 0"),
        ("k_link_max_n_per_m", 100.0, "k_link_max_n_per_m must exceed"),
        ("total_length_m", 0.2, "total_length_m must exceed flexible_length_m"),
        ("motor_inertia_kg_m2", math.inf, "motor_inertia_kg_m2 must be finite"),
        ("link_damping_nms_per_rad", -1.0, "link_damping_nms_per_rad must be ≥ 0"),
        ("payload_mass_kg", "heavy", "payload_mass_kg must be a real number"),
    ],
)
def test_validation_names_the_field(field, value, needle):
    with pytest.raises(ValueError, match=needle.replace("(", r"\(").replace("]", r"\]")):
        RigParams(**{field: value})


def test_nominal_errors_scale_payload_and_inertia():
    p = RigParams()
    n = p.with_nominal_errors(0.8, 0.9)
    assert n.payload_mass_kg == pytest.approx(0.064)
    assert n.motor_inertia_kg_m2 == pytest.approx(0.00227 * 0.9)
    with pytest.raises(ValueError, match="payload_scale"):
        p.with_nominal_errors(0.0, 1.0)
