"""Inverse kinematics on any :class:`~services.robot.driver.RobotDriver`'s forward kinematics.

Damped least squares with a null-space pull towards a preferred posture, warm-started from the
previous solution along a path, so a path is checked with the joint configurations the arm
would actually pass through (used by the safety checks before execution).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.robot.control import orientation_error
from shared.geometry import quat_to_matrix

FloatArray = NDArray[np.float64]


class ArmKinematics(Protocol):
    """What IK and the safety checks need of an arm: its forward kinematics and joint limits
    (every :class:`~services.robot.driver.RobotDriver` has them)."""

    joint_limits: FloatArray

    def forward_kinematics(self, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]: ...


@dataclass
class IKResult:
    q: FloatArray
    position_error: float  # m
    rotation_error: float  # rad
    converged: bool


def solve_ik(
    driver: ArmKinematics,
    pose: ArrayLike,
    q0: ArrayLike,
    posture: ArrayLike | None = None,
    iterations: int = 60,
    pos_tol: float = 1e-3,
    rot_tol: float = np.deg2rad(0.5),
    damping: float = 1e-3,
    max_step: float = 0.3,
    respect_limits: bool = False,
) -> IKResult:
    """Joint configuration reaching ``pose`` ``[x y z qx qy qz qw]``, starting at ``q0``.

    By default joint limits are not enforced (the safety check wants to see a solution that
    leaves them, to say which joint); ``respect_limits`` clamps every iterate into the limits.
    """
    p = np.asarray(pose, dtype=np.float64)
    target_pos, target_R = p[:3], quat_to_matrix(p[3:])
    q = np.asarray(q0, dtype=np.float64).copy()
    q_pref = q.copy() if posture is None else np.asarray(posture, dtype=np.float64)
    ep_n = er_n = np.inf
    for _ in range(iterations):
        pos, R, J = driver.forward_kinematics(q)
        ep = target_pos - pos
        er = orientation_error(target_R, R)
        ep_n, er_n = float(np.linalg.norm(ep)), float(np.linalg.norm(er))
        if ep_n < pos_tol and er_n < rot_tol:
            return IKResult(q, ep_n, er_n, True)
        e = np.r_[ep, er]
        JJt = J @ J.T + damping * np.eye(6)
        dq = J.T @ np.linalg.solve(JJt, e)
        J_pinv = J.T @ np.linalg.inv(JJt)
        dq += 0.2 * (np.eye(7) - J_pinv @ J) @ (q_pref - q)
        nrm = np.linalg.norm(dq)
        if nrm > max_step:
            dq *= max_step / nrm
        q = q + dq
        if respect_limits:
            q = np.clip(q, driver.joint_limits[:, 0] + 1e-3, driver.joint_limits[:, 1] - 1e-3)
        if respect_limits:
            q = np.clip(q, driver.joint_limits[:, 0] + 1e-3, driver.joint_limits[:, 1] - 1e-3)
    return IKResult(q, ep_n, er_n, ep_n < pos_tol and er_n < rot_tol)
