"""The driver boundary: what the controller needs from an arm (no simulator here).

A real torque-controlled arm (an iiwa through FRI, a Franka through libfranka, the thesis' SARA)
would implement :class:`RobotDriver`: read the joint state, give the model quantities the
controller needs (end-effector pose, Jacobian and its rate, joint-space inertia, Coriolis
torques), take joint torques *on top of* its own gravity compensation, command the gripper,
engage the brakes, and pace the control cycle. Everything above this module (control, safety,
teaching, execution, the bus service) only talks to this interface.

The simulation package's ``MuJoCoDriver`` is the simulated arm: one control cycle is one
physics step of its ``World`` (2 ms → 500 Hz by default). Gravity compensation ``g(q)`` is
done by MuJoCo's ``gravcomp`` on every arm and gripper body, which is what a real arm's
built-in compensation does (exactly, with no payload model). Brakes are modelled as a large
dry-friction limit on the arm joints, so an e-stop stops the arm through physics, not by
overwriting velocities. The simulated teacher's hand acts through
``MuJoCoDriver.apply_hand_wrench``, which has no counterpart on a real arm (there, a person
pushes).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass
class ArmState:
    """One reading of the arm, all in the robot base frame."""

    t: float  # s, the driver's clock (simulated time for MuJoCo)
    q: FloatArray  # (7,) rad
    dq: FloatArray  # (7,) rad/s
    tau: FloatArray  # (7,) Nm commanded (excluding gravity)
    ee_pose: FloatArray  # (7,) [x y z qx qy qz qw]
    ee_rot: FloatArray  # (3, 3) rotation of the end-effector (same as ee_pose's quaternion)
    ee_twist: FloatArray  # (6,) [v, ω] m/s, rad/s
    gripper_width: float  # m between the fingers
    gripper_command: float  # commanded opening 0 (closed) .. 1 (open)
    brakes: bool


@dataclass
class ArmDynamics:
    """Model quantities at the current state, what Cartesian impedance control needs."""

    ee_pos: FloatArray  # (3,)
    ee_rot: FloatArray  # (3, 3)
    jacobian: FloatArray  # (6, 7) [linear; angular] at the end-effector
    jdot_qdot: FloatArray  # (6,) J̇ q̇
    mass_matrix: FloatArray  # (7, 7)
    coriolis: FloatArray  # (7,) c(q, q̇) (gravity excluded: the driver compensates it)
    coulomb_friction: FloatArray  # (7,) Nm, the joints' dry friction (for feed-forward compensation)


class RobotDriver(ABC):
    """An arm a controller can drive; see the module docstring."""

    #: control period in seconds
    dt: float
    #: joint limits (7, 2) rad and torque limits (7,) Nm
    joint_limits: FloatArray
    torque_limits: FloatArray

    @abstractmethod
    def state(self) -> ArmState: ...

    @abstractmethod
    def dynamics(self) -> ArmDynamics: ...

    @abstractmethod
    def command_torque(self, tau: ArrayLike) -> None:
        """Joint torques for the next cycle, on top of gravity compensation (clipped to limits)."""

    @abstractmethod
    def command_gripper(self, opening: float) -> None:
        """Gripper opening 0 (close with the force limit) .. 1 (fully open)."""

    @abstractmethod
    def set_brakes(self, engaged: bool) -> None: ...

    @abstractmethod
    def step(self) -> None:
        """Run one control cycle (simulation: one physics step; real arm: wait for the next tick)."""

    @abstractmethod
    def forward_kinematics(self, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(position (3,), rotation (3, 3), jacobian (6, 7))`` of the end-effector at ``q``."""

    @property
    def time(self) -> float:
        """s on the driver's clock (what :attr:`ArmState.t` reads)."""
        return self.state().t

    def kinematics(self) -> Any:
        """Forward kinematics and joint limits usable from another thread than the control loop's
        (trajectories are checked in a worker thread). A driver whose ``forward_kinematics``
        shares state with the control cycle returns a detached copy (MuJoCo does)."""
        return self
