"""The simulated arm: :class:`MuJoCoDriver`, a :class:`~services.robot.driver.RobotDriver` over a
:class:`services.sim.world.World` (see :mod:`services.robot.driver` for the contract).

One control cycle is one physics step (2 ms → 500 Hz by default). Gravity compensation is
MuJoCo's ``gravcomp``; brakes are a large dry-friction limit on the arm joints; the simulated
teacher's hand pushes through :meth:`MuJoCoDriver.apply_hand_wrench`.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.robot.driver import ArmDynamics, ArmState, RobotDriver
from services.sim.world import World
from shared.geometry import matrix_to_quat

FloatArray = NDArray[np.float64]

BRAKE_TORQUE = 300.0  # Nm of dry friction per joint when the brakes are engaged
JOINT_FRICTION = 0.1  # Nm of dry friction per joint otherwise (as robosuite models the iiwa)


class MuJoCoDriver(RobotDriver):
    """The simulated iiwa of a :class:`World`."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.model = world.model
        self.data = world.data
        self.dt = world.timestep
        self.joint_limits = world.joint_range.copy()
        self.torque_limits = world.torque_limit.copy()
        nv = self.model.nv
        self._jp = np.zeros((3, nv))
        self._jr = np.zeros((3, nv))
        self._jpd = np.zeros((3, nv))
        self._jrd = np.zeros((3, nv))
        self._M = np.zeros((nv, nv))
        self._tau = np.zeros(7)
        self._gripper = 1.0
        self._brakes = False
        self._kin_data = mujoco.MjData(self.model)
        self._dof = world.arm_dof
        self._solref_free = self.model.dof_solref[self._dof].copy()
        self._solimp_free = self.model.dof_solimp[self._dof].copy()
        self._ee_body = world.ee_body
        self._hand_body = world.ee_body
        self._state_cache: tuple[tuple[Any, ...], ArmState] | None = None

    # -- RobotDriver ---------------------------------------------------------------------------
    def state(self) -> ArmState:
        d = self.data
        key = (float(d.time), d.qpos.tobytes(), d.qvel.tobytes(), self._gripper, self._brakes)
        if self._state_cache is not None and self._state_cache[0] == key:
            s = self._state_cache[1]
            s.tau = self._tau.copy()
            return s
        J = self._jacobian(self.data)
        s = ArmState(
            t=float(d.time),
            q=self.world.q(),
            dq=self.world.dq(),
            tau=self._tau.copy(),
            ee_pose=self.world.ee_pose(),
            ee_rot=d.site_xmat[self.world.ee_site].reshape(3, 3).copy(),
            ee_twist=J @ d.qvel[self._dof],
            gripper_width=self.world.gripper_width(),
            gripper_command=self._gripper,
            brakes=self._brakes,
        )
        self._state_cache = (key, s)
        return s

    def _jacobian(self, d: mujoco.MjData) -> FloatArray:
        mujoco.mj_jacSite(self.model, d, self._jp, self._jr, self.world.ee_site)
        return np.vstack([self._jp[:, self._dof], self._jr[:, self._dof]])

    def dynamics(self) -> ArmDynamics:
        m, d = self.model, self.data
        J = self._jacobian(d)
        site_pos = d.site_xpos[self.world.ee_site].copy()
        mujoco.mj_jacDot(m, d, self._jpd, self._jrd, site_pos, self._ee_body)
        Jd = np.vstack([self._jpd[:, self._dof], self._jrd[:, self._dof]])
        mujoco.mj_fullM(m, d, self._M)
        idx = self._dof
        M = self._M[np.ix_(idx, idx)]
        # bias = c(q, q̇) + g(q); gravcomp supplies g(q) for the arm bodies (passive force)
        coriolis = d.qfrc_bias[idx] - d.qfrc_gravcomp[idx]
        return ArmDynamics(
            ee_pos=site_pos,
            ee_rot=d.site_xmat[self.world.ee_site].reshape(3, 3).copy(),
            jacobian=J,
            jdot_qdot=Jd @ d.qvel[idx],
            mass_matrix=M,
            coriolis=coriolis,
            coulomb_friction=np.full(7, 0.0 if self._brakes else JOINT_FRICTION),
        )

    def command_torque(self, tau: ArrayLike) -> None:
        t = np.asarray(tau, dtype=np.float64).reshape(7)
        if not np.all(np.isfinite(t)):
            t = np.zeros(7)  # never send NaN to motors
        self._tau = np.clip(t, -self.torque_limits, self.torque_limits)
        self.data.ctrl[self.world.arm_act] = self._tau

    def command_gripper(self, opening: float) -> None:
        self._gripper = float(np.clip(opening, 0.0, 1.0))
        self.world.set_gripper(self._gripper)

    def set_brakes(self, engaged: bool) -> None:
        self._brakes = bool(engaged)
        self.model.dof_frictionloss[self._dof] = BRAKE_TORQUE if engaged else JOINT_FRICTION
        # a brake grips within a couple of physics steps: direct damping 0.9/dt on the friction
        # constraint (negative solref = [-stiffness, -damping]) and an almost hard impedance
        self.model.dof_solref[self._dof] = [-1.0, -0.9 / self.dt] if engaged else self._solref_free
        self.model.dof_solimp[self._dof] = [0.99, 0.999, 0.001, 0.5, 2.0] if engaged else self._solimp_free

    def step(self) -> None:
        mujoco.mj_step(self.model, self.data)

    def forward_kinematics(self, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        d = self._kin_data
        d.qpos[:] = self.data.qpos
        d.qpos[self.world.arm_qpos] = np.asarray(q, dtype=np.float64)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        J = self._jacobian(d)
        return d.site_xpos[self.world.ee_site].copy(), d.site_xmat[self.world.ee_site].reshape(3, 3).copy(), J

    def kinematics(self) -> _DetachedKinematics:
        """A copy with its own ``MjData`` and buffers: ``forward_kinematics`` here writes into
        ``_kin_data`` and the Jacobian buffers the control cycle also uses, so a worker thread
        checking a trajectory must not call it."""
        return _DetachedKinematics(self)

    # -- simulation only -------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    def apply_hand_wrench(self, force: ArrayLike, torque: ArrayLike) -> None:
        """A hand pushing the end-effector: force (N) at the gripper site, torque (Nm), world frame.

        ``xfrc_applied`` acts at the body's centre of mass, so the moment of the force about the
        site is added to the torque.
        """
        f = np.asarray(force, dtype=np.float64)
        tq = np.asarray(torque, dtype=np.float64)
        p_site = self.data.site_xpos[self.world.ee_site]
        p_com = self.data.xipos[self._hand_body]
        self.data.xfrc_applied[self._hand_body, :3] = f
        r = p_site - p_com
        moment = np.array([r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]])
        self.data.xfrc_applied[self._hand_body, 3:] = tq + moment

    def clear_hand_wrench(self) -> None:
        self.data.xfrc_applied[self._hand_body] = 0.0

    def ee_quat(self) -> FloatArray:
        return matrix_to_quat(self.data.site_xmat[self.world.ee_site].reshape(3, 3))


class _DetachedKinematics:
    """Forward kinematics of a :class:`MuJoCoDriver`'s arm on data of its own (thread-safe as
    long as each thread has its own copy). The model is shared and only read; the objects and
    fingers stay where they were when the copy was made (the arm's chain does not depend on them)."""

    def __init__(self, driver: MuJoCoDriver) -> None:
        self.model = driver.model
        self.joint_limits = driver.joint_limits.copy()
        self._world = driver.world
        self._data = mujoco.MjData(self.model)
        self._data.qpos[:] = driver.data.qpos
        self._qpos = driver.world.arm_qpos
        self._site = driver.world.ee_site
        self._dof = driver.world.arm_dof
        nv = self.model.nv
        self._jp = np.zeros((3, nv))
        self._jr = np.zeros((3, nv))

    def forward_kinematics(self, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        d = self._data
        d.qpos[self._qpos] = np.asarray(q, dtype=np.float64)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_jacSite(self.model, d, self._jp, self._jr, self._site)
        J = np.vstack([self._jp[:, self._dof], self._jr[:, self._dof]])
        return d.site_xpos[self._site].copy(), d.site_xmat[self._site].reshape(3, 3).copy(), J


def kinematics_driver(timestep: float) -> MuJoCoDriver:
    """An arm-only simulated driver: what the robot's preparer process builds its kinematics from
    (named by :class:`services.sim.robot_backend.SimBackend` as its ``kinematics_factory``)."""
    return MuJoCoDriver(World((), timestep=timestep))
