"""Planning from an arbitrary state to rest at a target (beyond the paper), delegated to Ruckig.

The paper stops at rest-to-rest moves (§3.4.2). A smooth stop or a re-plan mid-motion starts from
a moving state (q, q̇, q̈), possibly outside the limits; Ruckig (Berscheid & Kröger, RSS 2021) is a
well-kept, exact time-optimal jerk-limited generator for that case, so it is used as is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import ruckig
from numpy.typing import ArrayLike, NDArray

from vsl._validate import check_finite, check_positive, finite_array

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class OnlineTrajectory:
    """A time-optimal trajectory from a given state to rest at ``target_rad``, computed by Ruckig.

    ``phase_durations_s`` and ``phase_jerks`` list the constant-jerk phases, including a leading
    braking phase when the start violated the velocity or acceleration limit.
    """

    target_rad: float
    duration_s: float
    phase_durations_s: tuple[float, ...]
    phase_jerks: tuple[float, ...]
    _trajectory: Any

    def sample(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Position [rad], velocity [rad/s], acceleration [rad/s²], jerk [rad/s³] at times t [s].

        After ``duration_s`` the trajectory rests at the target.
        """
        tt = np.atleast_1d(finite_array("t", t))
        out = np.empty((4, tt.size))
        bounds = np.concatenate([[0.0], np.cumsum(self.phase_durations_s)])
        jerks = np.append(np.asarray(self.phase_jerks), 0.0)
        for i, ti in enumerate(tt.ravel()):
            p, v, a = self._trajectory.at_time(float(np.clip(ti, 0.0, self.duration_s)))
            k = int(np.searchsorted(bounds, ti, side="right")) - 1
            jerk = jerks[k] if 0 <= ti < self.duration_s else 0.0
            out[:, i] = p[0], v[0], a[0], jerk
        done = tt >= self.duration_s
        out[0, done] = self.target_rad
        out[1:, done] = 0.0
        shape = np.shape(t)
        return (out[0].reshape(shape), out[1].reshape(shape), out[2].reshape(shape),
                out[3].reshape(shape))


def plan_to_rest(
    position_rad: float,
    velocity_rad_s: float,
    acceleration_rad_s2: float,
    target_rad: float,
    v_max: float,
    a_max: float,
    j_max: float,
) -> OnlineTrajectory:
    """Time-optimal jerk-limited trajectory from (q, q̇, q̈) to rest at ``target_rad``.

    Raises
    ------
    ValueError
        For non-finite states or non-positive limits (the message names the argument), or when
        Ruckig reports the input as infeasible.
    """
    check_finite("target_rad", target_rad)
    traj = _solve(position_rad, velocity_rad_s, acceleration_rad_s2, v_max, a_max, j_max,
                  float(target_rad))
    durations, jerks = _phases(traj)
    return OnlineTrajectory(float(target_rad), float(traj.duration), durations, jerks, traj)


def _solve(position_rad: float, velocity_rad_s: float, acceleration_rad_s2: float,
           v_max: float, a_max: float, j_max: float, target_rad: float | None) -> Any:
    """Ruckig's trajectory to rest, at ``target_rad`` or (None) wherever the stop ends."""
    for name, value in (("position_rad", position_rad), ("velocity_rad_s", velocity_rad_s),
                        ("acceleration_rad_s2", acceleration_rad_s2)):
        check_finite(name, value)
    limits = [check_positive(n, x) for n, x in (("v_max", v_max), ("a_max", a_max),
                                                ("j_max", j_max))]
    inp = ruckig.InputParameter(1)
    if target_rad is None:
        inp.control_interface = ruckig.ControlInterface.Velocity
    else:
        inp.target_position = [target_rad]
    inp.current_position = [float(position_rad)]
    inp.current_velocity = [float(velocity_rad_s)]
    inp.current_acceleration = [float(acceleration_rad_s2)]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = ([x] for x in limits)
    traj = ruckig.Trajectory(1)
    result = ruckig.Ruckig(1).calculate(inp, traj)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise ValueError(f"no trajectory from this state with these limits (Ruckig: {result})")
    return traj


def _phases(traj: Any) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Constant-jerk phases of a 1-DoF Ruckig trajectory, the braking pre-phase included."""
    prof = traj.profiles[0][0]
    brake = [(t, j) for t, j in zip(prof.brake.t, prof.brake.j, strict=False) if t > 0]
    if prof.brake.duration <= 0:
        brake = []
    return (tuple(float(t) for t in [*(t for t, _ in brake), *prof.t]),
            tuple(float(j) for j in [*(j for _, j in brake), *prof.j]))


def plan_stop(
    position_rad: float,
    velocity_rad_s: float,
    acceleration_rad_s2: float,
    v_max: float,
    a_max: float,
    j_max: float,
) -> OnlineTrajectory:
    """Time-optimal jerk-limited stop from (q, q̇, q̈) to rest, wherever that is (Ruckig's
    velocity interface); ``target_rad`` of the result is where the arm comes to rest."""
    traj = _solve(position_rad, velocity_rad_s, acceleration_rad_s2, v_max, a_max, j_max, None)
    end = float(traj.at_time(traj.duration)[0][0])
    durations, jerks = _phases(traj)
    return OnlineTrajectory(end, float(traj.duration), durations, jerks, traj)
