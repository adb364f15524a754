"""The simulated teacher's hand: a PD "hand" that pushes the floating arm along waypoints.

Kinesthetic teaching in simulation: the robot is in zero-gravity mode and the teacher pushes the
end-effector with a wrench (``xfrc_applied`` through :meth:`MuJoCoDriver.apply_hand_wrench`),
a PD "hand" (1000 N/m, 141 Ns/m, 30 Nm/rad, 6 Nms/rad, |F| ≤ 40 N) following a path the teacher
has in mind (:class:`Waypoint`, joined by minimum-jerk segments). The recorded motion is the
arm's physics response to that push, never written into the state. The teacher also presses the
gripper button: before closing or opening it waits until the hand has settled (< 3 mm, < 2°).
Which path, for which task: :mod:`services.sim.task_paths` and the task files (``tasks/``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from services.robot.arm import Robot
from services.robot.control import orientation_error
from services.robot.trajectory import min_jerk
from services.sim.driver import MuJoCoDriver
from shared.geometry import quat_angle, quat_to_matrix

FloatArray = NDArray[np.float64]


@dataclass
class HandGains:
    stiffness: float = 1000.0  # N/m
    damping: float = 141.0  # Ns/m
    rot_stiffness: float = 30.0  # Nm/rad
    rot_damping: float = 6.0  # Nms/rad
    max_force: float = 40.0  # N
    max_torque: float = 6.0  # Nm
    integral: float = 3000.0  # N/(m·s): a person adapts to a carried weight within a second or so
    max_integral_force: float = 10.0  # N


@dataclass
class Waypoint:
    """Where the hand goes next, how long it takes, and what it does on arrival."""

    pose: FloatArray
    duration: float
    gripper: float | None = None  # press the gripper button on arrival (0 close, 1 open)
    settle: bool = False  # wait until settled before the gripper action
    dwell: float = 0.0  # s to wait after arriving (and after the gripper action)
    bulge: FloatArray = field(default_factory=lambda: np.zeros(3))  # m, peak sideways offset


@dataclass
class TeachOutcome:
    duration: float  # s simulated
    tracking_rms: float  # m between the hand's reference and the end-effector
    peak_force: float  # N
    completed: bool  # every waypoint reached in time
    unsettled: list[str] = field(default_factory=list)  # where the hand could not settle, and how far off


class SimulatedTeacher:
    """Pushes the end-effector of a zero-gravity :class:`Robot` along planned waypoints."""

    def __init__(self, robot: Robot, driver: MuJoCoDriver, gains: HandGains | None = None) -> None:
        self.robot = robot
        self.driver = driver
        self.gains = gains or HandGains()
        self._integral = np.zeros(3)

    def _push(
        self, p_ref: FloatArray, v_ref: FloatArray, R_ref: FloatArray, w_ref: FloatArray
    ) -> tuple[float, float]:
        s = self.robot.driver.state()
        g = self.gains
        e = p_ref - s.ee_pose[:3]
        self._integral = np.clip(
            self._integral + e * self.driver.dt,
            -g.max_integral_force / g.integral,
            g.max_integral_force / g.integral,
        )
        F = g.stiffness * e + g.damping * (v_ref - s.ee_twist[:3]) + g.integral * self._integral
        nf = float(np.linalg.norm(F))
        if nf > g.max_force:
            F *= g.max_force / nf
        er = orientation_error(R_ref, s.ee_rot)
        T = g.rot_stiffness * er + g.rot_damping * (w_ref - s.ee_twist[3:])
        nt = float(np.linalg.norm(T))
        if nt > g.max_torque:
            T *= g.max_torque / nt
        self.driver.apply_hand_wrench(F, T)
        return float(np.linalg.norm(p_ref - s.ee_pose[:3])), min(nf, g.max_force)

    def guide(
        self,
        waypoints: list[Waypoint],
        speed: float = 1.0,
        timing: tuple[float, ...] = (),
        settle_timeout: float = 3.0,
    ) -> TeachOutcome:
        """Guide the arm through ``waypoints``; the robot must be in zero-gravity mode.

        The hand lets go (its wrench is cleared) however this ends, also when the robot refuses a
        command midway (e-stop).
        """
        if self.robot.mode != "zero_gravity":
            raise RuntimeError(f"the teacher needs zero-gravity mode, the robot is in {self.robot.mode!r}")
        try:
            return self._guide(waypoints, speed, timing, settle_timeout)
        finally:
            self.driver.clear_hand_wrench()

    def _guide(
        self, waypoints: list[Waypoint], speed: float, timing: tuple[float, ...], settle_timeout: float
    ) -> TeachOutcome:
        dt = self.driver.dt
        t_start = self.driver.time
        self._integral = np.zeros(3)
        errors: list[float] = []
        peak = 0.0
        completed = True
        unsettled: list[str] = []
        current = self.robot.driver.state().ee_pose.copy()
        for k, wp in enumerate(waypoints):
            scale = (timing[k] if k < len(timing) else 1.0) / speed
            T = max(wp.duration * scale, 0.3)
            # a person's wrist and arm have top speeds: ≤ 1.2 rad/s and ≤ 0.4 m/s at the peak
            turn = float(quat_angle(current[3:], wp.pose[3:]))
            T = max(T, 1.875 * turn / 1.2, 1.875 * float(np.linalg.norm(wp.pose[:3] - current[:3])) / 0.4)
            r0 = Rotation.from_quat(current[3:])
            rel = (r0.inv() * Rotation.from_quat(wp.pose[3:])).as_rotvec()
            R0 = r0.as_matrix()
            angle = float(np.linalg.norm(rel))
            axis = rel / angle if angle > 1e-12 else np.array([0.0, 0.0, 1.0])
            Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            Kx2 = Kx @ Kx
            w_dir = R0 @ rel  # world-frame angular velocity direction × angle
            n = int(round(T / dt))
            for i in range(1, n + 1):
                s = i / n
                b = min_jerk(s)
                bd = 30 * s**2 * (1 - s) ** 2 / T  # d/dt of the minimum-jerk blend
                hump, hump_d = np.sin(np.pi * s), np.pi * np.cos(np.pi * s) / T
                p_ref = current[:3] + b * (wp.pose[:3] - current[:3]) + hump * wp.bulge
                v_ref = bd * (wp.pose[:3] - current[:3]) + hump_d * wp.bulge
                th = b * angle
                R_ref = R0 @ (np.eye(3) + np.sin(th) * Kx + (1.0 - np.cos(th)) * Kx2)
                w_ref = w_dir * bd
                e, f = self._push(p_ref, v_ref, R_ref, w_ref)
                errors.append(e)
                peak = max(peak, f)
                self.robot.step()
            target_R = quat_to_matrix(wp.pose[3:])
            if wp.settle:
                waited = 0.0
                while waited < settle_timeout:
                    e, f = self._push(wp.pose[:3], np.zeros(3), target_R, np.zeros(3))
                    self.robot.step()
                    waited += dt
                    st = self.robot.driver.state()
                    ang = np.linalg.norm(orientation_error(target_R, st.ee_rot))
                    if e < 0.003 and ang < np.deg2rad(2.0) and np.linalg.norm(st.ee_twist[:3]) < 0.01:
                        break
                else:
                    completed = False
                    unsettled.append(
                        f"waypoint {k}: {e * 1000:.1f} mm, {np.degrees(ang):.1f}°, "
                        f"{np.linalg.norm(st.ee_twist[:3]) * 1000:.0f} mm/s after {settle_timeout:.0f} s"
                    )
            if wp.gripper is not None:
                self.robot.set_gripper(wp.gripper)
            for _ in range(int(round(wp.dwell / dt))):
                self._push(wp.pose[:3], np.zeros(3), target_R, np.zeros(3))
                self.robot.step()
            current = wp.pose.copy()
        self.driver.clear_hand_wrench()
        err = np.asarray(errors) if errors else np.zeros(1)
        return TeachOutcome(
            self.driver.time - t_start, float(np.sqrt(np.mean(err**2))), peak, completed, unsettled
        )


def teacher_for(robot: Robot, driver: MuJoCoDriver) -> SimulatedTeacher:
    return SimulatedTeacher(robot, driver)
