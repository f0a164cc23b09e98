"""The safety settings every item is checked against when it starts, in one frozen value."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from vsl_lab.rig.base import RigLimits, SpeedLimit
from vsl_lab.services.validation import (
    DEFAULT_SPEED_MARGIN,
    ActiveModel,
    RunBounds,
    check_spec,
    speed_limit_for,
)
from vsl_lab.specs import ImpactSpec, MotionSpec


@dataclass(frozen=True)
class SafetyPolicy:
    """What the interlock's check at start and the rig's speed supervisor enforce.

    Built once from the settings (``hic_max``, ``speed_margin``, the run bounds); the rig's
    limits are the ones it reported when the item starts (:meth:`at`), as a bridged rig reports
    its own on connecting."""

    hic_max: float = 0.01
    """Largest head injury criterion a collision may reach: the bound behind eq. (62) [s]
    (settings ``hic_max``; default as the settings')."""
    speed_margin: float = DEFAULT_SPEED_MARGIN
    """Fraction above the limit at which the rig's supervisor stops the arm [-]."""
    bounds: RunBounds | None = None
    """The largest run accepted (None: :class:`RunBounds`' defaults)."""
    limits: RigLimits = dataclasses.field(default_factory=RigLimits)
    """The rig's limits (stiffness range, impact speed, contact force)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hic_max) and self.hic_max > 0):
            raise ValueError(f"hic_max must be a finite number > 0, got {self.hic_max!r}")
        if not (math.isfinite(self.speed_margin) and 0 < self.speed_margin <= 0.5):
            raise ValueError(f"speed_margin must be in (0, 0.5], got {self.speed_margin!r}")

    def at(self, limits: RigLimits) -> SafetyPolicy:
        """This policy with the rig's current ``limits``."""
        return self if limits == self.limits else dataclasses.replace(self, limits=limits)

    def check(self, spec: MotionSpec | ImpactSpec, model: ActiveModel) -> None:
        """Raise :class:`~vsl_lab.errors.Invalid` if the rig must not run ``spec``
        (predicting with ``model``)."""
        check_spec(spec, self.limits, self.hic_max, bounds=self.bounds, model=model)

    def speed_limit(self, spec: MotionSpec | ImpactSpec, model: ActiveModel) -> SpeedLimit:
        """The limit the rig supervises while it runs ``spec``."""
        return speed_limit_for(spec, self.limits, self.hic_max, self.speed_margin, model=model)
