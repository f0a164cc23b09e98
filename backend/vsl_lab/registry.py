"""The one declaration of every run metric and spec parameter: name, label, unit, kinds.

The database's metric and parameter columns (checked by a test), the filter language's fields,
the response model's metric fields, the CLI's columns and the dashboard (through
``GET /api/v1/registry``) all derive from :data:`METRICS` and :data:`PARAMETERS`. Adding a
metric is one entry here plus an Alembic migration for its column.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from vsl_lab.db.states import QUEUE_STATES

Kind = Literal["motion", "excitation", "impact"]
KINDS: tuple[Kind, ...] = ("motion", "excitation", "impact")
BOTH: tuple[Kind, ...] = KINDS
"""Every kind (the name predates excitation runs)."""
MOTION: tuple[Kind, ...] = ("motion", "excitation")
"""Kinds that move the arm along a reference (an excitation is a motion for identification)."""
ParamType = Literal["number", "integer", "enum", "string"]

RUN_STATES = ("running", "completed", "failed", "aborted", "interrupted")
"""The words of a run's ``status`` (a queue item cancelled before it started has no run)."""


@dataclass(frozen=True)
class Metric:
    """A summary figure of a run, stored as a nullable float column of ``runs``."""

    name: str
    """Column and API name, with its unit (``tip_deflection_rms_mm``)."""
    label: str
    """Short human label for tables and axes, without the unit."""
    unit: str
    """Unit as printed on an axis ("" for a dimensionless figure)."""
    kinds: tuple[Kind, ...]
    """The experiment kinds that produce it (None on the others)."""
    description: str


@dataclass(frozen=True)
class Parameter:
    """A spec field that is also a column of ``runs`` (so it can be filtered and sorted)."""

    name: str
    label: str
    unit: str
    kinds: tuple[Kind, ...]
    type: ParamType
    values: tuple[str, ...] | None = None
    """The allowed words of an ``enum``; None otherwise."""


METRICS: tuple[Metric, ...] = (
    Metric("duration_s", "duration", "s", BOTH,
           "motion: the planned move's duration; impact: the length of the record"),
    Metric("hic15", "HIC15", "", ("impact",),
           "Head Injury Criterion over 15 ms windows of the head acceleration (eq. 58)"),
    Metric("hic15_first_phase", "HIC15, first contact phase", "", ("impact",),
           "HIC15 within the first contact phase only"),
    Metric("peak_force_n", "peak contact force", "N", ("impact",),
           "largest contact force between the link and the dummy head"),
    Metric("peak_head_accel_g", "peak head acceleration", "g", ("impact",),
           "largest acceleration of the dummy head"),
    Metric("tip_deflection_rms_mm", "tip deflection RMS ψ", "mm", MOTION,
           "ψ of eq. (89): RMS of the link's tip deflection over the run"),
    Metric("tracking_error_rms_rad", "tracking error RMS", "rad", MOTION,
           "RMS of the hub angle's error q1 − q_d over the run"),
    Metric("tracking_error_max_rad", "tracking error max", "rad", MOTION,
           "largest |q1 − q_d| over the run"),
    Metric("peak_speed_rad_s", "peak hub speed", "rad/s", BOTH,
           "largest |q̇1|, to compare with VC (impact: the rebound after the contact included)"),
    Metric("peak_torque_nm", "peak torque", "N·m", MOTION,
           "largest |τ| of the motor"),
)

PARAMETERS: tuple[Parameter, ...] = (
    Parameter("controller", "controller", "", BOTH, "enum", ("PD", "PDESO", "PDESODF")),
    Parameter("stiffness_mode", "stiffness mode", "", BOTH, "enum", ("scheduled", "constant")),
    Parameter("link_mode", "link mode", "", ("impact",), "enum", ("VSL", "CSL")),
    Parameter("covering", "covering", "", ("impact",), "enum", ("rigid", "foam")),
    Parameter("target_angle_rad", "target angle", "rad", MOTION, "number"),
    Parameter("v_max_rad_s", "VC (velocity limit)", "rad/s", MOTION, "number"),
    Parameter("a_max_rad_s2", "AC (acceleration limit)", "rad/s²", MOTION, "number"),
    Parameter("j_max_rad_s3", "JC (jerk limit)", "rad/s³", MOTION, "number"),
    Parameter("impact_speed_m_s", "impact speed", "m/s", ("impact",), "number"),
    Parameter("seed", "seed", "", BOTH, "integer"),
)

RUN_FIELDS: tuple[Parameter, ...] = (
    Parameter("id", "run", "", BOTH, "integer"),
    Parameter("kind", "kind", "", BOTH, "enum", KINDS),
    Parameter("status", "status", "", BOTH, "enum", RUN_STATES),
    Parameter("n_samples", "samples", "", BOTH, "integer"),
    Parameter("sample_rate_hz", "sample rate", "Hz", BOTH, "number"),
    Parameter("calibration_id", "calibration", "", BOTH, "integer"),
    Parameter("campaign_id", "campaign", "", BOTH, "integer"),
    Parameter("rig_mode", "rig", "", BOTH, "string"),
    Parameter("software_version", "software version", "", BOTH, "string"),
)
"""The run's own columns that a filter or sort may name (besides times and ``tag``)."""

TIME_FIELDS = ("created_at", "started_at", "finished_at")
"""Times, compared with ISO 8601 strings."""

METRIC_NAMES = tuple(m.name for m in METRICS)
PARAMETER_NAMES = tuple(p.name for p in PARAMETERS)


def metric(name: str) -> Metric:
    return {m.name: m for m in METRICS}[name]


def as_json() -> dict[str, object]:
    """What ``GET /api/v1/registry`` answers."""
    return {
        "metrics": [{"name": m.name, "label": m.label, "unit": m.unit, "kinds": list(m.kinds),
                     "description": m.description} for m in METRICS],
        "parameters": [{"name": p.name, "label": p.label, "unit": p.unit,
                        "kinds": list(p.kinds), "type": p.type,
                        "values": list(p.values) if p.values is not None else None}
                       for p in PARAMETERS],
        "states": {"queue": list(QUEUE_STATES), "run": list(RUN_STATES)},
    }
