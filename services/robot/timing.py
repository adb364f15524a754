"""Predicted trajectories made executable: brought to rest at their last pose, slowed to the robot's limits.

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

from collections.abc import Callable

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
    t: FloatArray,
    poses: FloatArray,
    gripper: FloatArray,
    deceleration: float = 0.4,
    angular_deceleration: float = 1.2,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """When a trajectory ends in motion (a demonstration recording stops while the hand still
    retreats), slow its end down in time so that it arrives **at rest at its last pose**: the
    path is kept, only its last ``w`` seconds are stretched to ``2 w`` with the pace falling
    linearly to zero (the motion decelerates at about ``v_end / 2w``, ``w`` chosen for
    ``deceleration`` and ``angular_deceleration``; the whole trajectory when it is shorter).

    Why not a braking tail beyond the end (what this did before): the tail carried on
    ``v²/(2·deceleration)`` past the last pose — 15 mm for a 0.1 m move in 1 s, 1.35 m for one
    in 0.1 s — so the executed path did not end where the prediction did.
    """
    from scipy.interpolate import CubicSpline
    from scipy.spatial.transform import Rotation, Slerp

    t = np.asarray(t, float)
    p = np.asarray(poses, float)
    g = np.asarray(gripper, float)
    dt_end = float(t[-1] - t[-2])
    v_end = float(np.linalg.norm(p[-1, :3] - p[-2, :3])) / dt_end
    dots = np.clip(np.abs(np.sum(p[-1, 3:] * p[-2, 3:])), 0.0, 1.0)
    w_end = 2.0 * float(np.arccos(dots)) / dt_end
    if v_end < 1e-3 and w_end < 1e-2:
        return t, p, g
    duration = float(t[-1] - t[0])
    # original seconds that get stretched (2 w new seconds, pace 1 → 0)
    w = min(duration, max(0.15, v_end / (2.0 * deceleration), w_end / (2.0 * angular_deceleration)))
    t_a = float(t[-1]) - w
    keep = t < t_a - 1e-9
    n = max(int(np.ceil(2.0 * w / 0.01)), 12)
    u = np.linspace(0.0, 1.0, n + 1)[1:]
    src = t_a + w * (2.0 * u - u**2)  # original time at new time t_a + 2 w u: d/du = 2 w (1 - u)
    src[-1] = t[-1]
    tt = t - t[0]
    pos = CubicSpline(tt, p[:, :3], bc_type="clamped", axis=0)(src - t[0])
    quat = Slerp(tt, Rotation.from_quat(p[:, 3:]))(src - t[0]).as_quat()
    pos[-1], quat[-1] = p[-1, :3], p[-1, 3:]
    idx = np.clip(np.searchsorted(t, src, side="right") - 1, 0, len(t) - 1)
    t_new = t_a + 2.0 * w * u
    if not np.any(keep):  # the whole trajectory is stretched: start from its first pose
        return (
            np.r_[t[0], t_new],
            np.vstack([p[:1], np.hstack([pos, quat])]),
            np.r_[g[0], g[idx]],
        )
    return np.r_[t[keep], t_new], np.vstack([p[keep], np.hstack([pos, quat])]), np.r_[g[keep], g[idx]]


def prepare_execution(
    t: FloatArray,
    poses: FloatArray,
    gripper: FloatArray,
    max_speed: float = RETIME_SPEED,
    max_angular: float = RETIME_ANGULAR,
    max_acceleration: float = SPLINE_ACCELERATION,
    max_angular_acceleration: float = SPLINE_ANGULAR_ACCELERATION,
    cancelled: Callable[[], bool] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A predicted trajectory as it is sent to the robot: brought to rest, slowed where needed.

    ``cancelled`` is polled between the steps and the warp's passes (the robot's worker stops
    preparing a request whose caller was answered; :class:`~services.robot.trajectory.Cancelled`).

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
    from services.robot.trajectory import Cancelled, Trajectory
    from services.robot.trajectory import retime as warp

    t2, p2, g2 = come_to_rest(t, poses, gripper)
    dense = Trajectory.from_arrays(*hold_while_gripping(*resample(t2, p2, g2)))
    if cancelled is not None and cancelled():
        raise Cancelled("preparation abandoned")
    traj = warp(
        dense,
        max_speed,
        max_angular,
        max_acceleration,
        max_angular_acceleration,
        margin=1.0,
        iterations=10,
        cancelled=cancelled,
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
