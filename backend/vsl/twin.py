"""A model of a particular rig: the digital twin a calibration produces (beyond the paper).

:class:`RigModel` is the plant the simulator runs for a rig: its :class:`RigParams`, the plant
imperfections it was found to have (friction, regulator lag, a load torque), which replace a
run's own, and optionally its sensors' noise (what a rig *records*). The controller keeps the
model it was built on (the rig's nominal one); only the plant changes.

It is what ``vsl.identify`` returns (``Identification.model()``), what the lab's simulated rig
and safety interlock run once a calibration is active, and what the rig emulator plays when it
is given a hidden "true" rig (``vsl-lab rig-emulator --truth FILE``). ``contacts`` holds the
contact laws identified from impact runs (``vsl.identify_contact``), by covering: an impact
with that covering and no contact of its own is predicted with the identified law.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from vsl._validate import InvalidParameter
from vsl.contact import CONTACTS, ContactLaw
from vsl.params import RigParams
from vsl.sensors import SensorNoise
from vsl.sim import Imperfections, MotionExperiment

PLANT_IMPERFECTIONS: tuple[str, ...] = ("coulomb_friction_nm", "viscous_friction_nms_per_rad",
                                        "friction_smoothing_rad_s", "pressure_lag_s",
                                        "disturbance_torque_nm")
"""Imperfections that belong to the plant (a model sets them); the others describe the
controller's belief or the sensors and stay each run's own."""


@dataclass(frozen=True)
class RigModel:
    """A rig's plant: parameters, plant imperfections, and (optionally) its sensors."""

    params: RigParams = field(default_factory=RigParams)
    imperfections: dict[str, float] = field(default_factory=dict)
    """Plant imperfections (names of :data:`PLANT_IMPERFECTIONS`) that replace a run's own."""
    sensors: SensorNoise | None = None
    """What the rig records: ``None`` records the plant's state (as the simulator does)."""
    contacts: dict[str, ContactLaw] = field(default_factory=dict)
    """Identified contact laws by covering (keys of :data:`vsl.contact.CONTACTS`)."""

    def __post_init__(self) -> None:
        for covering, law in self.contacts.items():
            if covering not in CONTACTS or not isinstance(law, ContactLaw):
                raise InvalidParameter("contacts", f"contacts maps a covering (one of "
                                       f"{sorted(CONTACTS)}) to a ContactLaw, got "
                                       f"{covering!r}: {type(law).__name__}")
        for name, value in self.imperfections.items():
            if name not in PLANT_IMPERFECTIONS:
                raise InvalidParameter("imperfections", f"{name!r} is not a plant imperfection; "
                                       f"a rig model may set {PLANT_IMPERFECTIONS}")
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise InvalidParameter("imperfections", f"{name} must be a finite number, "
                                       f"got {value!r}")
        overrides: dict[str, Any] = dict(self.imperfections)
        replace(Imperfections(), **overrides)  # the core's own checks

    def apply(self, experiment: MotionExperiment) -> MotionExperiment:
        """``experiment`` with this rig's plant imperfections in place of its own."""
        if not self.imperfections:
            return experiment
        overrides: dict[str, Any] = dict(self.imperfections)
        return replace(experiment, imperfections=replace(experiment.imperfections, **overrides))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description (``from_dict`` reads it back)."""
        out: dict[str, Any] = {"params": asdict(self.params),
                               "imperfections": dict(self.imperfections)}
        if self.sensors is not None:
            out["sensors"] = asdict(self.sensors)
        if self.contacts:
            out["contacts"] = {c: {"stiffness": law.stiffness, "exponent": law.exponent,
                                   "restitution": law.restitution}
                               for c, law in sorted(self.contacts.items())}
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RigModel:
        """Read ``{"params": {...}, "imperfections": {...}, "sensors": {...}}``; every key is
        optional, unknown keys are refused by name."""
        if not isinstance(data, dict):
            raise InvalidParameter("model", "a rig model must be a JSON object")
        unknown = set(data) - {"params", "imperfections", "sensors", "contacts"}
        if unknown:
            raise InvalidParameter("model", f"unknown keys {sorted(unknown)}; a rig model has "
                                   "params, imperfections, sensors and contacts")
        params = _build(RigParams, data.get("params") or {}, "params")
        sensors = (_build(SensorNoise, data["sensors"], "sensors")
                   if data.get("sensors") is not None else None)
        imps = data.get("imperfections") or {}
        if not isinstance(imps, dict):
            raise InvalidParameter("imperfections", "imperfections must be a JSON object")
        contacts = data.get("contacts") or {}
        if not isinstance(contacts, dict):
            raise InvalidParameter("contacts", "contacts must be a JSON object of coverings")
        laws = {c: _build(ContactLaw, v, f"contacts.{c}") for c, v in contacts.items()}
        return cls(params, dict(imps), sensors, laws)

    @classmethod
    def load(cls, path: str | Path) -> RigModel:
        """Read a model from a JSON file."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:  # JSONDecodeError, UnicodeDecodeError
            raise InvalidParameter("model", f"cannot read the rig model {path}: {exc}") from exc
        return cls.from_dict(data)


def _build(cls: Any, values: Any, what: str) -> Any:
    if not isinstance(values, dict):
        raise InvalidParameter(what, f"{what} must be a JSON object")
    names = {f.name for f in fields(cls)}
    unknown = set(values) - names
    if unknown:
        raise InvalidParameter(what, f"unknown {what} {sorted(unknown)}; known: {sorted(names)}")
    return cls(**values)
