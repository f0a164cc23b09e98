"""Experiment specs as the API receives them, and their conversion to the core's experiments.

Every field has its unit in its name, a default from the paper, and bounds; NaN and infinities
are refused. The conversion runs the core's own validation too, so that nothing the simulator
would reject is ever queued.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Annotated, Any, ClassVar, Literal, TypeVar, get_args

from pydantic import BaseModel, ConfigDict, Field, field_validator

from vsl import InvalidParameter
from vsl.contact import ContactLaw
from vsl.control import ControllerGains
from vsl.excitation import Excitation
from vsl.impact import ImpactExperiment
from vsl.sim import Imperfections, MotionExperiment
from vsl_lab.errors import Invalid

_GAINS, _IMP = ControllerGains(), Imperfections()
_MOTION, _IMPACT = MotionExperiment(), ImpactExperiment()
"""The core's defaults: every default below is read from these, never typed again."""


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    unused_fields: ClassVar[frozenset[str]] = frozenset()
    """Fields this kind inherits but does not use (not offered to sweeps)."""


class GainsSpec(_Spec):
    """Controller gains (defaults: the paper's motion test). The ranges bound what a spec may
    ask for; within them the safety interlock still refuses an unstable loop or one whose
    predicted speed exceeds the limit."""

    kp: float = Field(_GAINS.kp, gt=0, le=400, description="K_P [1/s²], in (0, 400]")
    kd: float = Field(_GAINS.kd, gt=0, le=100, description="K_D [1/s], in (0, 100]")
    eso_gains: tuple[Annotated[float, Field(gt=0, le=1e4)], Annotated[float, Field(gt=0, le=1e8)],
                     Annotated[float, Field(gt=0, le=1e11)]] = Field(
        _GAINS.eso_gains,
        description="ESO gains [β1 1/s in (0, 1e4], β2 1/s² in (0, 1e8], β3 1/s³ in (0, 1e11]]")
    alpha1: float = Field(_GAINS.alpha1, gt=-1, le=10, description="α1 [-], in (-1, 10]")
    alpha2: float = Field(_GAINS.alpha2, gt=0, le=100, description="α2 [1/s], in (0, 100]")
    derivative_cutoff_hz: float = Field(_GAINS.derivative_cutoff_hz, ge=1, le=1000,
                                        description="derivative low-pass [Hz], in [1, 1000]")
    slow_manifold: Literal["paper", "with_disturbance"] = _GAINS.slow_manifold
    eso_discretization: Literal["pole_mapped", "euler", "zoh_input"] = _GAINS.eso_discretization


class ImperfectionsSpec(_Spec):
    """Plant imperfections of the simulated rig (see ``vsl.sim.Imperfections``), bounded to
    what a small geared servo rig plausibly has."""

    coulomb_friction_nm: float = Field(_IMP.coulomb_friction_nm, ge=0, le=0.2,
                                       description="[N·m], in [0, 0.2]")
    viscous_friction_nms_per_rad: float = Field(_IMP.viscous_friction_nms_per_rad, ge=0, le=0.1,
                                                description="[N·m·s/rad], in [0, 0.1]")
    nominal_payload_scale: float = Field(_IMP.nominal_payload_scale, ge=0.5, le=2,
                                         description="[-], in [0.5, 2]")
    nominal_inertia_scale: float = Field(_IMP.nominal_inertia_scale, ge=0.5, le=2,
                                         description="[-], in [0.5, 2]")
    encoder_counts_per_rev: int = Field(_IMP.encoder_counts_per_rev, ge=0, le=2**24,
                                        description="[counts/rev], 0 (ideal) or 2^10 … 2^24")
    strain_gauge_noise_m: float = Field(_IMP.strain_gauge_noise_m, ge=0, le=1e-4,
                                        description="[m], in [0, 1e-4]")
    pressure_lag_s: float = Field(_IMP.pressure_lag_s, ge=0, le=1, description="[s], in [0, 1]")

    @field_validator("encoder_counts_per_rev")
    @classmethod
    def _encoder(cls, value: int) -> int:
        if 0 < value < 2**10:
            raise ValueError("must be 0 (an ideal encoder) or at least 1024 counts/rev")
        return value


class MotionSpec(_Spec):
    """A rest-to-rest motion test (§4.2); the defaults are the paper's."""

    kind: Literal["motion"] = "motion"
    controller: Literal["PD", "PDESO", "PDESODF"] = _MOTION.controller
    target_angle_rad: float = Field(_MOTION.target_angle_rad, ge=-4 * math.pi, le=4 * math.pi)
    v_max_rad_s: float = Field(_MOTION.v_max_rad_s, ge=1e-3, le=20,
                               description="VC [rad/s], in [1e-3, 20]")
    a_max_rad_s2: float = Field(_MOTION.a_max_rad_s2, ge=1e-3, le=50,
                                description="AC [rad/s²], in [1e-3, 50]")
    j_max_rad_s3: float = Field(_MOTION.j_max_rad_s3, ge=1e-3, le=500,
                                description="JC [rad/s³], in [1e-3, 500]")
    stiffness_mode: Literal["scheduled", "constant"] = _MOTION.stiffness_mode
    k_min_n_per_m: float = Field(_MOTION.k_min_n_per_m, gt=0, le=1e5)
    k_max_n_per_m: float = Field(_MOTION.k_max_n_per_m, gt=0, le=1e5)
    k_constant_n_per_m: float = Field(_MOTION.k_constant_n_per_m, gt=0, le=1e5)
    settle_s: float = Field(_MOTION.settle_s, ge=0, le=60)
    gains: GainsSpec = GainsSpec()
    imperfections: ImperfectionsSpec = ImperfectionsSpec()
    seed: int = Field(_MOTION.seed, ge=0, le=2**31 - 1)
    realtime: bool = False
    """Pace the run in real time (for watching); scripts default to as fast as possible."""
    store_series: bool = True
    """Keep the run's samples; ``false`` keeps only its metrics (e.g. for a large sweep)."""


_EXC = Excitation()


class ExcitationSpec(MotionSpec):
    """An identification run (``vsl.excitation``): at each constant link stiffness a windowed
    multisine about the current angle, then rest-to-rest moves, within VC/AC/JC; the safety
    interlock and the rig's speed supervisor apply as to any motion. ``target_angle_rad``,
    ``stiffness_mode`` and the K fields of a motion are unused."""

    kind: Literal["excitation"] = "excitation"  # type: ignore[assignment]
    unused_fields: ClassVar[frozenset[str]] = frozenset({
        "target_angle_rad", "stiffness_mode", "k_min_n_per_m", "k_max_n_per_m",
        "k_constant_n_per_m"})
    controller: Literal["PD", "PDESO", "PDESODF"] = "PD"
    """PD by default: identification re-simulates the run, and the observer's amplification
    of the encoder's steps is the part of a run a model reproduces least well."""
    v_max_rad_s: float = Field(0.8, ge=1e-3, le=20, description="VC [rad/s], in [1e-3, 20]")
    a_max_rad_s2: float = Field(20.0, ge=1e-3, le=50, description="AC [rad/s²], in [1e-3, 50]")
    j_max_rad_s3: float = Field(400.0, ge=1e-3, le=500,
                                description="JC [rad/s³], in [1e-3, 500]")
    settle_s: float = Field(0.3, ge=0, le=60)
    stiffness_levels_n_per_m: list[Annotated[float, Field(gt=0, le=1e5)]] = Field(
        [600.0, 3900.0], min_length=1, max_length=8,
        description="link stiffness of each segment [N/m], 1 to 8 values within the rig's range")
    multisine_s: float = Field(3.0, ge=0, le=30, description="multisine per stiffness [s]")
    f_min_hz: float = Field(_EXC.f_min_hz, ge=0.05, le=50, description="lowest tone [Hz]")
    f_max_hz: float = Field(_EXC.f_max_hz, ge=0.05, le=50, description="highest tone [Hz]")
    tones: int = Field(_EXC.tones, ge=1, le=32, description="tones, log-spaced")
    amplitude_max_rad: float = Field(_EXC.amplitude_max_rad, gt=0, le=1.0,
                                     description="largest multisine excursion [rad]")
    moves_rad: list[Annotated[float, Field(ge=-math.pi, le=math.pi)]] = Field(
        list(_EXC.moves_rad), max_length=8,
        description="rest-to-rest moves after each multisine [rad], each in [-π, π]")
    rest_s: float = Field(0.3, ge=0, le=10, description="hold between segments [s]")

    def excitation(self) -> Excitation:
        return _build(Excitation, "", stiffness_levels_n_per_m=tuple(
            self.stiffness_levels_n_per_m), multisine_s=self.multisine_s,
            f_min_hz=self.f_min_hz, f_max_hz=self.f_max_hz, tones=self.tones,
            amplitude_max_rad=self.amplitude_max_rad, moves_rad=tuple(self.moves_rad),
            rest_s=self.rest_s)


class ContactSpec(_Spec):
    """A Hunt–Crossley contact law F = k δ^n (1 + λ δ̇) (``vsl.contact.ContactLaw``)."""

    stiffness: float = Field(ge=1, le=1e10, description="k [N/m^n], in [1, 1e10]")
    exponent: float = Field(ge=1, le=3, description="n [-], in [1, 3]")
    restitution: float = Field(ge=0.05, le=1, description="e [-], in [0.05, 1]")


class ImpactSpec(_Spec):
    """An impact test against the dummy head (§4.3)."""

    kind: Literal["impact"] = "impact"
    link_mode: Literal["VSL", "CSL"] = _IMPACT.link_mode
    covering: Literal["rigid", "foam"] = _IMPACT.covering
    impact_speed_m_s: float = Field(_IMPACT.impact_speed_m_s, ge=0.01, le=1.0,
                                    description="[m/s], in [0.01, 1]")
    controller: Literal["PD", "PDESO", "PDESODF"] = _IMPACT.controller
    force_threshold_n: float = Field(_IMPACT.force_threshold_n, gt=0, le=1000,
                                     description="contact force that cuts the torque [N]")
    detection_delay_s: float = Field(_IMPACT.detection_delay_s, ge=0, le=0.1,
                                     description="force crossing → torque cut [s]")
    contact_cut_s: float = Field(
        _IMPACT.contact_cut_s, gt=0, le=0.02,
        description="the rig cuts the torque this long after the first contact whatever the "
                    "force [s], in (0, 0.02]")
    contact_cut_rad: float = Field(
        _IMPACT.contact_cut_rad, gt=0, le=0.05,
        description="the rig cuts the torque once the hub is this far past the contact angle "
                    "[rad], in (0, 0.05]")
    k_min_n_per_m: float = Field(_IMPACT.k_min_n_per_m, gt=0, le=1e5)
    k_max_n_per_m: float = Field(_IMPACT.k_max_n_per_m, gt=0, le=1e5)
    contact: ContactSpec | None = None
    record_s: float = Field(_IMPACT.record_s, ge=0.015, le=2.0)
    gains: GainsSpec = GainsSpec()
    imperfections: ImperfectionsSpec = ImperfectionsSpec()
    seed: int = Field(_IMPACT.seed, ge=0, le=2**31 - 1)
    realtime: bool = False
    store_series: bool = True
    """Keep the run's samples; ``false`` keeps only its metrics."""


ExperimentSpec = Annotated[MotionSpec | ExcitationSpec | ImpactSpec, Field(discriminator="kind")]


SpecClass = type[MotionSpec] | type[ExcitationSpec] | type[ImpactSpec]
SPEC_CLASSES: dict[str, SpecClass] = {
    cls.model_fields["kind"].default: cls for cls in get_args(get_args(ExperimentSpec)[0])}
"""Each kind's spec class, read from :data:`ExperimentSpec`'s union: a kind added there is
known everywhere that asks this (sweeps, the rig's checks, the registry's test)."""


def spec_class(kind: str) -> SpecClass:
    """The spec class of ``kind``; a 422 naming the known kinds otherwise."""
    try:
        return SPEC_CLASSES[kind]
    except KeyError:
        message = f"unknown kind {kind!r}; one of {', '.join(SPEC_CLASSES)}"
        raise Invalid(message, [{"path": "kind", "message": message}]) from None


class BatchSpec(_Spec):
    items: list[ExperimentSpec] = Field(min_length=1)


T = TypeVar("T")


def _build(cls: Callable[..., T], prefix: str, **fields: Any) -> T:
    """``cls(**fields)``; the core's :class:`InvalidParameter` becomes a 422 whose path is
    ``prefix`` plus the field the core named."""
    try:
        return cls(**fields)
    except InvalidParameter as exc:
        raise Invalid(str(exc), [{"path": f"{prefix}{exc.name}", "message": str(exc)}]) from exc


EXCITATION_FIELDS = frozenset(ExcitationSpec.model_fields) - frozenset(MotionSpec.model_fields)
"""The fields an excitation adds to a motion spec."""


def to_core(spec: MotionSpec | ImpactSpec) -> MotionExperiment | ImpactExperiment:
    """The core experiment for a spec; the core's errors become 422s naming the field."""
    data: dict[str, Any] = spec.model_dump(exclude={"kind", "realtime", "store_series", "gains",
                                                    "imperfections", "contact",
                                                    *EXCITATION_FIELDS})
    gains = _build(ControllerGains, "gains.", **spec.gains.model_dump())
    imperfections = _build(Imperfections, "imperfections.", **spec.imperfections.model_dump())
    if isinstance(spec, ExcitationSpec):
        return _build(MotionExperiment, "", gains=gains, imperfections=imperfections,
                      excitation=spec.excitation(), **data)
    if isinstance(spec, MotionSpec):
        return _build(MotionExperiment, "", gains=gains, imperfections=imperfections, **data)
    contact = (_build(ContactLaw, "contact.", **spec.contact.model_dump())
               if spec.contact else None)
    return _build(ImpactExperiment, "", gains=gains, imperfections=imperfections,
                  contact=contact, **data)


def summary_columns(spec: MotionSpec | ImpactSpec) -> dict[str, Any]:
    """The spec's fields that become indexed columns of the run."""
    common = {"kind": spec.kind, "controller": spec.controller, "seed": spec.seed}
    if isinstance(spec, ExcitationSpec):
        return {**common, "stiffness_mode": "constant", "v_max_rad_s": spec.v_max_rad_s,
                "a_max_rad_s2": spec.a_max_rad_s2, "j_max_rad_s3": spec.j_max_rad_s3}
    if isinstance(spec, MotionSpec):
        return {**common, "stiffness_mode": spec.stiffness_mode,
                "target_angle_rad": spec.target_angle_rad, "v_max_rad_s": spec.v_max_rad_s,
                "a_max_rad_s2": spec.a_max_rad_s2, "j_max_rad_s3": spec.j_max_rad_s3}
    return {**common, "link_mode": spec.link_mode, "covering": spec.covering,
            "impact_speed_m_s": spec.impact_speed_m_s,
            "stiffness_mode": "scheduled" if spec.link_mode == "VSL" else "constant"}
