"""Checks a trajectory must pass before the arm moves, each failure with a reason a person can act on.

Checked on the smooth reference the controller will actually follow (the spline of
:class:`~services.robot.trajectory.TrajectorySampler` sampled at 100 Hz), in this order:
workspace box and table clearance, reach from the shoulder, end-effector speed and acceleration
(linear and angular), and joint limits along the path by inverse kinematics warm-started from the
current configuration (every 2 cm / 5°), so "reachable" means reachable by this arm from where
it is, without passing a joint limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.robot.driver import RobotDriver
from services.robot.kinematics import solve_ik
from services.robot.trajectory import Trajectory, TrajectorySampler
from services.robot.world import TABLE_Z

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


@dataclass(frozen=True)
class Rejection:
    code: str  # workspace | table | reach | speed | angular_speed | acceleration | angular_acceleration
    #           | joint_limits | malformed | busy | estop
    reason: str
    time: float | None = None  # s into the trajectory where it fails

    def __str__(self) -> str:
        return f"{self.code}: {self.reason}"


def check_trajectory(
    traj: Trajectory,
    driver: RobotDriver,
    q_now: ArrayLike,
    limits: SafetyLimits | None = None,
    rate: float = 100.0,
) -> Rejection | None:
    """``None`` when the trajectory is safe to execute from ``q_now``; else the first :class:`Rejection`."""
    lim = limits or SafetyLimits()
    sampler = TrajectorySampler(traj)
    ts, pos, vel, acc = sampler.dense(1.0 / rate)
    quats, omega, alpha = sampler.angular(1.0 / rate)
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
