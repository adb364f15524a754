"""Checks a trajectory must pass before the arm moves, each failure with a reason a person can act on.

Checked on the smooth reference the controller will actually follow (the spline of
:class:`~services.robot.trajectory.TrajectorySampler` sampled at 100 Hz), in this order:
finiteness of the whole reference (``not_finite``: a NaN passes every ``<`` and ``>``
comparison below, so without this an all-NaN reference from a pose at x = 1e308 passed the
table, workspace, reach and speed checks), workspace box and table clearance, reach from the
shoulder, end-effector speed and acceleration (linear and angular), and joint limits along the
path by inverse kinematics warm-started from the current configuration (every 2 cm / 5°), so
"reachable" means reachable by this arm from where it is, without passing a joint limit.
Before all of them, :func:`check_request_size` applies the hard limits of one request.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.robot.kinematics import ArmKinematics, solve_ik
from services.robot.trajectory import Cancelled, Trajectory, TrajectorySampler

__all__ = ["Cancelled", "Rejection", "SafetyLimits", "check_request_size", "check_trajectory"]
from services.robot.workcell import TABLE_Z

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SafetyLimits:
    workspace_min: tuple[float, float, float] = (0.20, -0.60, TABLE_Z + 0.012)  # m; z: pads above table
    workspace_max: tuple[float, float, float] = (0.90, 0.60, 0.80)
    shoulder: tuple[float, float, float] = (0.0, 0.0, 0.34)
    max_reach: float = 0.90  # m from the shoulder to the end-effector site
    max_speed: float = 0.50  # m/s
    max_angular_speed: float = 2.0  # rad/s (the iiwa's wrist joints turn ≤ 2.3 rad/s)
    max_acceleration: float = 3.0  # m/s²
    max_angular_acceleration: float = 8.0  # rad/s²
    joint_margin: float = np.deg2rad(3.0)  # rad kept from each joint limit
    ik_step: float = 0.02  # m between IK checks along the path
    ik_angle_step: float = np.deg2rad(5.0)


#: Hard limits of one execution request, checked before anything else is done with it. Why:
#: preparing (retiming, splining, IK along the path) costs time and memory in proportion to the
#: points and the duration — a 200k-point request once froze the control loop for 4 min and grew
#: the process by 440 MB. The worst request within these limits is prepared in about 2.5 s on
#: a quiet machine, inside the 14 s the robot gives itself by default to accept a request
#: (``services.robot.service.start_within``). A 100 Hz recording of 100 s or a skill's
#: prediction (a few hundred points, 10–40 s) are well inside.
MAX_POINTS = 10_000
#: s from the first to the last point of a request
MAX_DURATION_S = 120.0
#: bytes of the request's arrays (t, poses, gripper: 72 B a point; with position covariances
#: 144 B, so a request at the point limit must leave its covariances out)
MAX_TRAJECTORY_BYTES = 1_000_000
#: s of the prepared reference (after the approach, retiming, gripper dwells), what is tabulated
#: at the control period and checked by IK
MAX_PREPARED_DURATION_S = 300.0


@dataclass(frozen=True)
class Rejection:
    code: str  # workspace | table | reach | speed | angular_speed | acceleration | angular_acceleration
    #           | joint_limits | malformed | not_finite | too_large | busy | estop | commander
    #           | expired | moved | cancelled
    reason: str
    time: float | None = None  # s into the trajectory where it fails

    def __str__(self) -> str:
        return f"{self.code}: {self.reason}"


def check_request_size(*arrays: object) -> Rejection | None:
    """The hard limits (points, duration, bytes) of a request's arrays ``t, poses, gripper[,
    covariances]``, checked before any conversion or computation; ``None`` when within."""
    t = np.asarray(arrays[0]) if arrays else np.zeros(0)
    n = int(t.shape[0]) if t.ndim >= 1 else int(t.size)
    if n > MAX_POINTS:
        return Rejection("too_large", f"{n} points exceed the limit of {MAX_POINTS} points per request")
    size = sum(int(np.asarray(a).nbytes) for a in arrays if a is not None)
    if size > MAX_TRAJECTORY_BYTES:
        return Rejection(
            "too_large", f"{size} bytes of trajectory exceed the limit of {MAX_TRAJECTORY_BYTES} bytes"
        )
    if n >= 2 and t.ndim == 1 and np.issubdtype(t.dtype, np.number):
        with np.errstate(all="ignore"):
            span = float(t[-1]) - float(t[0])
        if not np.isfinite(span):
            return Rejection("malformed", "the trajectory's times are not finite")
        if span > MAX_DURATION_S:
            return Rejection(
                "too_large",
                f"a duration of {span:.4g} s exceeds the limit of {MAX_DURATION_S:g} s per request",
            )
    return None


def check_trajectory(
    traj: Trajectory,
    driver: ArmKinematics,
    q_now: ArrayLike,
    limits: SafetyLimits | None = None,
    rate: float = 100.0,
    cancelled: Callable[[], bool] | None = None,
    from_time: float = 0.0,
    sampler: TrajectorySampler | None = None,
) -> Rejection | None:
    """``None`` when the trajectory is safe to execute from ``q_now``; else the first :class:`Rejection`.

    ``from_time`` (s) checks only the part from then on, ``q_now`` being the configuration there:
    a new reference swapped in while an execution runs (:mod:`services.robot.replan`) is splined
    whole, as the controller follows it, and the part already behind the arm is not checked again.
    ``sampler``: the splines of ``traj`` when the caller built them already.

    ``driver`` only needs forward kinematics and joint limits (a thread of its own may pass a
    detached copy, :meth:`services.robot.driver.MuJoCoDriver.kinematics`). ``cancelled`` is
    polled along the IK walk (the long part); when it says so, :class:`Cancelled` is raised.
    """
    lim = limits or SafetyLimits()
    with np.errstate(all="ignore"):  # overflow shows as non-finite values, refused just below
        try:
            if sampler is None:
                sampler = TrajectorySampler(traj)
            ts, pos, vel, acc = sampler.dense(1.0 / rate)
            quats, omega, alpha = sampler.angular(1.0 / rate)
        except ValueError as exc:  # scipy refuses to spline through non-finite values
            return Rejection("not_finite", f"the reference cannot be built from these poses ({exc})")
    for name, arr in (
        ("position", pos),
        ("velocity", vel),
        ("acceleration", acc),
        ("orientation", quats),
        ("angular velocity", omega),
        ("angular acceleration", alpha),
    ):
        bad = ~np.all(np.isfinite(arr), axis=1)
        if np.any(bad):
            i = int(np.argmax(bad))
            return Rejection(
                "not_finite",
                f"the reference's {name} is not finite (NaN or infinite) at t = {ts[i]:.2f} s",
                float(ts[i]),
            )
    if from_time > 0.0:
        ahead = ts >= from_time - 1e-9
        ts, pos, vel, acc = ts[ahead], pos[ahead], vel[ahead], acc[ahead]
        quats, omega, alpha = quats[ahead], omega[ahead], alpha[ahead]
        if len(ts) == 0:
            return None
    lo, hi = np.asarray(lim.workspace_min), np.asarray(lim.workspace_max)
    below = pos[:, 2] < lo[2]
    if np.any(below):
        i = int(np.argmax(below))
        return Rejection(
            "table",
            f"end-effector at z = {pos[i, 2] * 1000:.0f} mm goes below the table clearance "
            f"({lo[2] * 1000:.0f} mm) at t = {ts[i]:.2f} s",
            float(ts[i]),
        )
    outside = np.any((pos < lo) | (pos > hi), axis=1)
    if np.any(outside):
        i = int(np.argmax(outside))
        return Rejection(
            "workspace",
            f"end-effector at {np.round(pos[i], 3).tolist()} m leaves the workspace "
            f"box {list(lim.workspace_min)}..{list(lim.workspace_max)} at t = {ts[i]:.2f} s",
            float(ts[i]),
        )
    reach = np.linalg.norm(pos - np.asarray(lim.shoulder), axis=1)
    if np.any(reach > lim.max_reach):
        i = int(np.argmax(reach > lim.max_reach))
        return Rejection(
            "reach",
            f"{reach[i]:.3f} m from the shoulder exceeds the reach of {lim.max_reach} m at t = {ts[i]:.2f} s",
            float(ts[i]),
        )
    checks = (
        ("speed", np.linalg.norm(vel, axis=1), lim.max_speed, "m/s"),
        ("angular_speed", np.linalg.norm(omega, axis=1), lim.max_angular_speed, "rad/s"),
        ("acceleration", np.linalg.norm(acc, axis=1), lim.max_acceleration, "m/s²"),
        ("angular_acceleration", np.linalg.norm(alpha, axis=1), lim.max_angular_acceleration, "rad/s²"),
    )
    for code, values, limit, unit in checks:
        if np.any(values > limit):
            i = int(np.argmax(values))
            return Rejection(
                code,
                f"peak {code.replace('_', ' ')} {values[i]:.2f} {unit} exceeds the limit "
                f"{limit} {unit} (at t = {ts[i]:.2f} s)",
                float(ts[i]),
            )
    # joint limits by IK along the path, warm-started from the current configuration
    q = np.asarray(q_now, dtype=np.float64).copy()
    jl = driver.joint_limits
    last_p: FloatArray | None = None
    last_q: FloatArray | None = None
    for i in range(len(ts)):
        if cancelled is not None and i % 50 == 0 and cancelled():
            raise Cancelled(f"check abandoned at t = {ts[i]:.2f} s")
        if last_p is not None and last_q is not None and i != len(ts) - 1:
            ang = 2 * np.arccos(min(1.0, abs(float(np.dot(quats[i], last_q)))))
            if np.linalg.norm(pos[i] - last_p) < lim.ik_step and ang < lim.ik_angle_step:
                continue
        res = solve_ik(driver, np.r_[pos[i], quats[i]], q, posture=q)
        if not res.converged:
            return Rejection(
                "reach",
                f"no joint configuration reaches {np.round(pos[i], 3).tolist()} m "
                f"(IK error {res.position_error * 1000:.1f} mm) at t = {ts[i]:.2f} s",
                float(ts[i]),
            )
        bad = (res.q < jl[:, 0] + lim.joint_margin) | (res.q > jl[:, 1] - lim.joint_margin)
        if np.any(bad):
            j = int(np.argmax(bad))
            return Rejection(
                "joint_limits",
                f"joint {j + 1} would reach {np.degrees(res.q[j]):.1f}° "
                f"(limit ±{np.degrees(jl[j, 1]):.0f}° less {np.degrees(lim.joint_margin):.0f}° "
                f"margin) at t = {ts[i]:.2f} s",
                float(ts[i]),
            )
        q, last_p, last_q = res.q, pos[i], quats[i]
    return None
