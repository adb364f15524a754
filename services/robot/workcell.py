"""Where the arm works: the table plane, the home posture and top-down orientations.

Facts of the work cell that the controller, the safety checks and the verbs need whatever
drives the arm (the simulation package or a real iiwa): kept here, free of
any simulator, so :mod:`services.robot` never imports one. The world frame is the robot base
frame; the table top is the plane ``z = TABLE_Z``. Poses are ``[x, y, z, qx, qy, qz, qw]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shared.geometry import matrix_to_quat

FloatArray = NDArray[np.float64]

TABLE_Z = 0.0

#: Joint configuration at home: end-effector 0.5 m in front, 0.45 m above the table, pointing down
#: with the fingers closing along world y (yaw π/2, see :func:`top_down_quat`). Joint 7 turns the
#: finger axis as ``yaw = π/2 − q7``, so any top grasp yaw in [0, π) keeps joint 7 within ±π/2.
HOME_Q = np.array([0.0, 0.26226, 0.0, -1.44476, 0.0, 1.43457, 0.0])
HOME_POSITION = np.array([0.5, 0.0, 0.45])
HOME_YAW = np.pi / 2


def top_down_quat(yaw: float = HOME_YAW) -> FloatArray:
    """End-effector orientation pointing down with the fingers closing along world ``(cos yaw, sin yaw)``."""
    R = np.diag([1.0, -1.0, -1.0])
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return matrix_to_quat(Rz @ R)


def grasp_yaw(axis_yaw: float) -> float:
    """The finger-axis yaw in [0, π) that closes the fingers along a direction of yaw ``axis_yaw``."""
    return float(np.mod(axis_yaw, np.pi))


def home_pose() -> FloatArray:
    """The end-effector pose at :data:`HOME_Q`."""
    return np.r_[HOME_POSITION, top_down_quat(HOME_YAW)]


__all__ = ["HOME_POSITION", "HOME_Q", "HOME_YAW", "TABLE_Z", "grasp_yaw", "home_pose", "top_down_quat"]
