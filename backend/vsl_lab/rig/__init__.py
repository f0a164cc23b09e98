"""Rig drivers: the interface the queue worker runs experiments through, and its implementations."""

from vsl_lab.rig.base import Rig, RigLimits, RigStatus, RunOutcome, RunSink
from vsl_lab.rig.simulated import SimulatedRig

__all__ = ["Rig", "RigLimits", "RigStatus", "RunOutcome", "RunSink", "SimulatedRig"]
