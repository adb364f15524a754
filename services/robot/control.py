"""Torque controllers for the arm: Cartesian impedance, zero gravity, and joint hold.

All controllers return joint torques *on top of* gravity compensation (the driver's job, see
:mod:`services.robot.driver`), so ``τ = g(q) + controller(...)`` is what reaches the motors.

Cartesian impedance (thesis 4.1.3 uses 750 N/m on SARA)::

    F = K e + D ė + Λ (a_d − J̇ q̇)          e = [p_d − p, log(R_d Rᵀ)],  ė = ẋ_d − J q̇
    τ = Jᵀ F + (I − Jᵀ J̄ᵀ) τ_null + c(q, q̇)    Λ = (J M⁻¹ Jᵀ)⁻¹,  J̄ = M⁻¹ Jᵀ Λ

- K: translational 750 N/m (thesis), rotational 150 Nm/rad — stiff enough to hold a 0.4 kg box
  level (its 0.1 m lever needs 0.4 Nm → 0.15° error) while keeping the hand compliant.
- D: critical damping per axis from the Cartesian inertia, ``D_i = 2 ζ sqrt(K_i Λ_ii)``, ζ = 1.
- Feed-forward ``Λ (a_d − J̇ q̇)`` of the planned acceleration and ``D ẋ_d`` of the planned
  velocity: without them the arm lags ``D v / K`` (≈ 60 mm at 0.2 m/s); with them a 0.5 m line at
  0.2 m/s tracks within a millimetre (see tests/robot/test_control.py).
- Dry friction feed-forward ``f_c tanh(q̇_plan / 0.02)`` along the planned joint velocity
  ``q̇_plan = J̄ ẋ_d`` (the joints' 0.1 Nm friction alone costs ~1 mm of lag).
- Null space: joint posture spring (10 Nm/rad, damping 2√10 ≈ 6.3 Nms/rad) towards the home
  posture through the dynamically consistent projector, which keeps the elbow from wandering
  without disturbing the end-effector.

Zero gravity (teaching): ``τ = −D_j q̇`` with light joint damping (2 Nms/rad), i.e. the arm
floats and a hand can push it anywhere; the elbow is damped so it does not drift in the null
space.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.robot.driver import ArmDynamics
from services.robot.workcell import HOME_Q

FloatArray = NDArray[np.float64]

FRICTION_SMOOTHING = 0.02  # rad/s: below this planned joint speed friction feed-forward fades out


def rotation_log(R: ArrayLike) -> FloatArray:
    """Rotation vector (axis · angle, rad) of a rotation matrix; robust near 0 and π."""
    R = np.asarray(R, dtype=np.float64)
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(c))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-6:
        return 0.5 * w
    if np.pi - angle < 1e-4:
        # axis from the symmetric part: R ≈ 2 a aᵀ − I
        a = np.sqrt(np.clip((np.diag(R) + 1.0) / 2.0, 0.0, None))
        i = int(np.argmax(a))
        a[(i + 1) % 3] *= np.sign(R[i, (i + 1) % 3]) if R[i, (i + 1) % 3] != 0 else 1.0
        a[(i + 2) % 3] *= np.sign(R[i, (i + 2) % 3]) if R[i, (i + 2) % 3] != 0 else 1.0
        return a / np.linalg.norm(a) * angle
    return w * (angle / (2.0 * np.sin(angle)))


def orientation_error(R_desired: ArrayLike, R: ArrayLike) -> FloatArray:
    """World-frame rotation vector that turns ``R`` into ``R_desired``."""
    return rotation_log(np.asarray(R_desired) @ np.asarray(R).T)


@dataclass
class CartesianTarget:
    """A desired end-effector state: pose, twist and its rate (world frame)."""

    position: FloatArray
    rotation: FloatArray
    velocity: FloatArray = field(default_factory=lambda: np.zeros(6))  # [v, ω]
    acceleration: FloatArray = field(default_factory=lambda: np.zeros(6))  # [a, α]


@dataclass
class ImpedanceGains:
    """Gains of :class:`CartesianImpedanceController` (SI units)."""

    translational_stiffness: float = 750.0  # N/m (thesis)
    rotational_stiffness: float = 150.0  # Nm/rad
    damping_ratio: float = 1.0
    nullspace_stiffness: float = 10.0  # Nm/rad
    nullspace_damping: float = 2.0 * np.sqrt(10.0)  # Nms/rad
    feedforward: bool = True


class CartesianImpedanceController:
    """Cartesian impedance with acceleration feed-forward and a null-space posture; see module doc."""

    def __init__(self, gains: ImpedanceGains | None = None, posture: ArrayLike = HOME_Q) -> None:
        self.gains = gains or ImpedanceGains()
        self.posture = np.asarray(posture, dtype=np.float64).copy()
        self._K = self.stiffness

    @property
    def stiffness(self) -> FloatArray:
        g = self.gains
        return np.r_[np.full(3, g.translational_stiffness), np.full(3, g.rotational_stiffness)]

    def torque(self, dyn: ArmDynamics, q: ArrayLike, dq: ArrayLike, target: CartesianTarget) -> FloatArray:
        q = np.asarray(q, dtype=np.float64)
        dq = np.asarray(dq, dtype=np.float64)
        J, M = dyn.jacobian, dyn.mass_matrix
        Minv_JT = np.linalg.solve(M, J.T)  # (7, 6)
        Lam = np.linalg.inv(J @ Minv_JT + 1e-6 * np.eye(6))
        K = self._K
        D = 2.0 * self.gains.damping_ratio * np.sqrt(K * np.clip(np.diag(Lam), 1e-6, None))
        e = np.concatenate([target.position - dyn.ee_pos, orientation_error(target.rotation, dyn.ee_rot)])
        twist = J @ dq
        if self.gains.feedforward:
            e_dot = target.velocity - twist
            F = K * e + D * e_dot + Lam @ (target.acceleration - dyn.jdot_qdot)
        else:
            F = K * e - D * twist
        tau_task = J.T @ F
        g = self.gains
        tau0 = g.nullspace_stiffness * (self.posture - q) - g.nullspace_damping * dq
        J_bar = Minv_JT @ Lam  # (7, 6) dynamically consistent generalised inverse
        tau_null = tau0 - J.T @ (J_bar.T @ tau0)
        tau = tau_task + tau_null + dyn.coriolis
        if self.gains.feedforward and np.any(target.velocity):
            # dry-friction feed-forward along the planned joint motion (smoothed sign);
            # the dynamically consistent inverse maps the planned twist to joint velocities
            dq_plan = J_bar @ target.velocity
            tau += dyn.coulomb_friction * np.tanh(dq_plan / FRICTION_SMOOTHING)
        return np.asarray(tau, dtype=np.float64)


@dataclass
class ZeroGravityController:
    """Floating arm for teaching: only light joint damping (gravity is compensated by the driver)."""

    joint_damping: float = 2.0  # Nms/rad

    def torque(self, dq: ArrayLike) -> FloatArray:
        return -self.joint_damping * np.asarray(dq, dtype=np.float64)
