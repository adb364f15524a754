"""Predicted trajectories made executable: brought to rest at the end, slowed to the robot's limits.

Why: a skill predicts with the demonstrations' mean duration; generalised to objects farther
apart than in the demonstrations, the same duration means higher speeds, which the robot's
safety check rightly refuses (0.5 m/s, 2 rad/s, 3 m/s², 8 rad/s²). And a demonstration
recording ends while the hand still retreats, so the prediction ends in motion. A local time
warp keeps the path (and where along it the gripper acts) and only slows down what is too fast;
the hand is held still while the gripper switches.

The robot service applies :func:`prepare_execution` to every execution request that names the
skill it was predicted from, before the safety checks (:mod:`services.robot.service`); the
demo's in-process evaluation calls it directly.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Speeds a predicted trajectory is slowed to before execution (the safety limits are 0.5 m/s and
#: 2 rad/s; a skill generalised to objects farther apart than in the demonstrations covers
#: more distance in the demonstrations' mean duration).
RETIME_SPEED = 0.30  # m/s
RETIME_ANGULAR = 0.9  # rad/s
#: peaks on the spline the robot follows (half the safety limits 3 m/s² and 8 rad/s²)
SPLINE_ACCELERATION = 1.5  # m/s²
SPLINE_ANGULAR_ACCELERATION = 4.0  # rad/s²


def come_to_rest(
    t: FloatArray, poses: FloatArray, gripper: FloatArray, deceleration: float = 0.4
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Append a braking tail when a trajectory ends in motion (a demonstration recording stops
    while the hand still retreats): the last velocity ramps down to zero at ``deceleration``,
    so the robot's spline does not have to stop within one sample interval."""
    t = np.asarray(t, float)
    p = np.asarray(poses, float)
    g = np.asarray(gripper, float)
    v_end = (p[-1, :3] - p[-2, :3]) / (t[-1] - t[-2])
    speed = float(np.linalg.norm(v_end))
    if speed < 1e-3:
        return t, p, g
    tau = max(0.3, speed / deceleration)
    s = np.linspace(0.0, 1.0, 12)[1:]
    tail = np.repeat(p[-1:], len(s), axis=0)
    tail[:, :3] = p[-1, :3] + np.outer(s - s**2 / 2, v_end * tau)
    return np.r_[t, t[-1] + s * tau], np.vstack([p, tail]), np.r_[g, np.full(len(s), g[-1])]


def prepare_execution(
    t: FloatArray,
    poses: FloatArray,
    gripper: FloatArray,
    max_speed: float = RETIME_SPEED,
    max_angular: float = RETIME_ANGULAR,
    max_acceleration: float = SPLINE_ACCELERATION,
    max_angular_acceleration: float = SPLINE_ANGULAR_ACCELERATION,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A predicted trajectory as it is sent to the robot: brought to rest, slowed where needed.

    The slow-down is a local time warp (:func:`services.robot.trajectory.retime`) measured on
    the spline the robot follows — the one the safety check samples — for speed, angular speed,
    and linear and **angular** acceleration: parts that are slow enough keep the demonstrated
    pace, fast parts are stretched, the path and where along it the gripper acts stay. Why not
    one uniform factor: a combined skill moves fast only where it hands over between two
    frames' parts (measured: 0.8 m/s for ~1 s of a 13 s prediction); stretching everything
    threefold for that second made a 13 s skill last 40–80 s. And finite differences of the
    prediction's samples underestimate what the spline through them does (refusals at
    8.2–13 rad/s² of angular acceleration were measured that way).
    """
    from services.robot.trajectory import Trajectory
    from services.robot.trajectory import retime as warp

    t2, p2, g2 = come_to_rest(t, poses, gripper)
    traj = warp(
        Trajectory.from_arrays(*hold_while_gripping(*resample(t2, p2, g2))),
        max_speed,
        max_angular,
        max_acceleration,
        max_angular_acceleration,
        margin=1.0,
        iterations=10,
    )
    return traj.t, traj.poses, traj.gripper


#: s the hand keeps still when the gripper command changes (the fingers take ~0.3 s to close or
#: open at their 20 N limit)
GRIPPER_DWELL = 0.4


def hold_while_gripping(
    t: FloatArray, poses: FloatArray, gripper: FloatArray, dwell: float = GRIPPER_DWELL, dt: float = 0.01
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The trajectory with the hand held still for ``dwell`` s wherever the gripper command
    switches (open ↔ closed at 0.5), as a person waits for a grip before pulling.

    Why: a prediction averages demonstrations whose release happened at slightly different
    times, so its retreat can begin while the fingers are still opening; measured on a combined
    skill, a seated ring was dragged 10 mm back out of the unit by fingers still touching it.
    """
    t = np.asarray(t, float)
    p = np.asarray(poses, float)
    g = np.asarray(gripper, float)
    closed = g < 0.5
    switches = np.flatnonzero(closed[1:] != closed[:-1]) + 1
    if len(switches) == 0 or dwell <= 0:
        return t, p, g
    n = max(int(round(dwell / dt)), 1)
    ts, ps, gs = [], [], []
    prev = 0
    shift = 0.0
    for k in switches.tolist():
        ts.append(t[prev:k] + shift)
        ps.append(p[prev:k])
        gs.append(g[prev:k])
        # the pose where the command switches, held (new command) for the dwell
        base = t[k - 1] + shift
        ts.append(base + dt * np.arange(1, n + 1))
        ps.append(np.repeat(p[k - 1 : k], n, axis=0))
        gs.append(np.full(n, g[k]))
        shift += n * dt
        prev = k
    ts.append(t[prev:] + shift)
    ps.append(p[prev:])
    gs.append(g[prev:])
    return np.concatenate(ts), np.concatenate(ps), np.concatenate(gs)


def resample(
    t: FloatArray, poses: FloatArray, gripper: FloatArray, dt: float = 0.01
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The trajectory every ``dt`` seconds (cubic positions, slerped orientations, the gripper
    command held from the previous sample): uniform density, as a recorded motion has, so the
    robot's reference is built the same way whatever the skill's point count."""
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, Slerp

    t = np.asarray(t, float)
    ts = np.arange(0.0, t[-1] - t[0] + 0.5 * dt, dt)
    ts[-1] = t[-1] - t[0]
    tt = t - t[0]
    pos = CubicSpline(tt, np.asarray(poses, float)[:, :3], bc_type="clamped", axis=0)(ts)
    quat = Slerp(tt, Rotation.from_quat(np.asarray(poses, float)[:, 3:]))(ts).as_quat()
    idx = np.clip(np.searchsorted(tt, ts, side="right") - 1, 0, len(tt) - 1)
    return ts, np.hstack([pos, quat]), np.asarray(gripper, float)[idx]
