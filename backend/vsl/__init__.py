"""vsl: the numerical core of VSL Lab (PRBM model, stiffness, planning, control, simulation,
HIC and the impact test).

Pure functions and small value types over numpy/scipy (compiled with numba where it is hot);
it never imports the web application.
"""

from vsl._validate import InvalidParameter
from vsl.control import Controller, ControllerGains
from vsl.impact import ImpactExperiment, ImpactResult, simulate_impact, simulate_impacts
from vsl.params import RigParams
from vsl.planning import Profile, Trajectory, plan_durations, plan_rest_to_rest
from vsl.replanning import OnlineTrajectory, plan_stop, plan_to_rest
from vsl.safety import SafetyModel, hic
from vsl.sim import (
    Imperfections,
    MotionExperiment,
    MotionMetrics,
    MotionResult,
    simulate_many,
    simulate_motion,
)
from vsl.stepper import MotionStepper, SpeedSupervisor

__all__ = [
    "Controller",
    "ControllerGains",
    "ImpactExperiment",
    "ImpactResult",
    "Imperfections",
    "InvalidParameter",
    "MotionExperiment",
    "MotionMetrics",
    "MotionResult",
    "MotionStepper",
    "OnlineTrajectory",
    "Profile",
    "RigParams",
    "SafetyModel",
    "SpeedSupervisor",
    "Trajectory",
    "hic",
    "plan_durations",
    "plan_rest_to_rest",
    "plan_stop",
    "plan_to_rest",
    "simulate_impact",
    "simulate_impacts",
    "simulate_many",
    "simulate_motion",
]
