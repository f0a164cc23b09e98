"""vsl: the numerical core of VSL Lab (PRBM model, stiffness, planning, control, simulation).

Pure functions and small value types over numpy/scipy (compiled with numba where it is hot);
it never imports the web application.
"""

from vsl.control import Controller, ControllerGains
from vsl.params import RigParams
from vsl.planning import Profile, Trajectory, plan_durations, plan_rest_to_rest
from vsl.replanning import OnlineTrajectory, plan_to_rest
from vsl.sim import (
    Imperfections,
    MotionExperiment,
    MotionMetrics,
    MotionResult,
    simulate_many,
    simulate_motion,
)

__all__ = [
    "Controller",
    "ControllerGains",
    "Imperfections",
    "MotionExperiment",
    "MotionMetrics",
    "MotionResult",
    "OnlineTrajectory",
    "Profile",
    "RigParams",
    "Trajectory",
    "plan_durations",
    "plan_rest_to_rest",
    "plan_to_rest",
    "simulate_many",
    "simulate_motion",
]
