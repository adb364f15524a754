"""Preparing an execution: the trajectory as it would run (with the approach from a start state),
its hard limits and safety verdict, and its tabulated reference.

A parallel gripper is symmetric under half a turn about its approach axis: a grasp with the hand
at yaw ψ and one at ψ + π close the same two fingers on the same two faces. So when a trajectory
that starts with the gripper open (nothing held) is refused for a joint limit, the robot also
checks the same motion with the hand turned by half a turn from its first grasp on
(:func:`half_turned`); everything the hand grasps then moves exactly as planned (the object's
pose in the hand is turned by π, and so is the hand: the two cancel), only the wrist differs —
joint 7 by about π. Why: a skill is taught one grasp in the object's frame, and for some object
yaws the wrist cannot turn that far from where it starts (measured for a taught "put the can in
the bowl": joint 7 needed 172–174° at a grasp 157° round from the start, limit 172°; the other
way round the turn is 23°). A person would take the other of the two equal grasps.

A mixin of :class:`services.robot.arm.Robot` (split from it along this seam). Pure: with a start
state and a kinematics copy given it touches nothing of the robot, so it may run in a worker
thread or the preparer process.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from services.robot.driver import ArmState, RobotDriver
from services.robot.records import ExecutionRejected, PreparedExecution
from services.robot.safety import (
    MAX_PREPARED_DURATION_S,
    Rejection,
    SafetyLimits,
    check_request_size,
    check_trajectory,
)
from services.robot.trajectory import (
    Trajectory,
    TrajectoryError,
    TrajectorySampler,
    min_jerk,
    point_to_point,
)
from services.robot.trajectory import retime as retime_trajectory
from shared.geometry import quat_angle

APPROACH_SPEED = 0.10  # m/s of the automatic approach to a trajectory's first pose
APPROACH_TOLERANCE = 0.005  # m: closer than this, no approach segment is added
#: m: the half-turn of :func:`half_turned` is complete before the hand comes this close to where
#: it first grasps (the descent onto the object is the planned one, turned)
TURN_CLEARANCE = 0.10
#: rad: the largest turn added between two samples (a sparser trajectory is not turned: its
#: spline between two samples half a turn apart would be undefined)
TURN_STEP = float(np.deg2rad(10.0))

log = logging.getLogger("skillweave.robot")


def half_turned(traj: Trajectory, sign: float, clearance: float = TURN_CLEARANCE) -> Trajectory | None:
    """``traj`` with the hand turned by ``sign``·π about its own approach axis (z) from its first
    grasp on; None where that is not the same motion or cannot be built.

    The same motion: the gripper is open at the start (nothing held) and closes at some point;
    from the first sample where its command falls below one half, every pose is turned by π, so
    whatever it grasps moves exactly as planned. Before it, the turn grows from 0 (minimum jerk
    in time) and is complete at the last sample at least ``clearance`` from the grasp position.
    None: the gripper is closed at the start or never closes, the trajectory starts within
    ``clearance`` of the grasp, or its samples are too sparse for the turn (> :data:`TURN_STEP`).
    """
    g = np.asarray(traj.gripper, float)
    if g[0] < 0.5:
        return None
    closing = np.flatnonzero(g < 0.5)
    if closing.size == 0:
        return None
    k = int(closing[0])
    grasp = traj.poses[k, :3]
    far = np.flatnonzero(np.linalg.norm(traj.poses[: k + 1, :3] - grasp, axis=1) >= clearance)
    if far.size == 0 or far[-1] == 0:
        return None
    j = int(far[-1])
    s = np.ones(len(traj.t))
    s[: j + 1] = min_jerk(traj.t[: j + 1] / traj.t[j])
    phi = sign * np.pi * s
    if np.max(np.abs(np.diff(phi))) > TURN_STEP:
        return None
    rot = Rotation.from_quat(traj.poses[:, 3:]) * Rotation.from_rotvec(np.outer(phi, [0.0, 0.0, 1.0]))
    q = rot.as_quat()
    flips = np.r_[1.0, np.sign(np.sum(q[1:] * q[:-1], axis=1))]
    q *= np.cumprod(np.where(flips == 0, 1.0, flips))[:, None]  # one hemisphere along the path
    return Trajectory(
        t=traj.t.copy(), poses=np.c_[traj.poses[:, :3], q], gripper=g.copy(), covariance=traj.covariance
    )


def _turning(traj: Trajectory) -> float:
    """rad the hand's orientation turns through along ``traj`` (the sum over its samples)."""
    q = traj.poses[:, 3:]
    dots = np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=1)), 0.0, 1.0)
    return float(np.sum(2.0 * np.arccos(dots)))


class PreparationMixin:
    """``validate`` and ``prepare`` of :class:`services.robot.arm.Robot`."""

    # provided by Robot
    driver: RobotDriver
    limits: SafetyLimits

    def validate(
        self,
        traj: Trajectory,
        start: ArmState | None = None,
        kinematics: Any = None,
        cancelled: Callable[[], bool] | None = None,
        retime: bool = False,
    ) -> tuple[Trajectory, Rejection | None]:
        """The trajectory as it would run (with an approach from ``start``, default: the arm now)
        and its safety verdict. ``kinematics`` (default: the driver) is what IK runs on; a thread
        other than the control loop passes a detached copy (:meth:`RobotDriver.kinematics`).
        Refused for a joint limit, a trajectory that grasps is checked once more with the hand
        half a turn round for its grasp (:func:`half_turned`), and runs so when that passes.
        ``retime``: slowed down where too fast (:func:`services.robot.trajectory.retime`)."""
        s = self.driver.state() if start is None else start
        kin = self.driver if kinematics is None else kinematics
        full, rejection = self._checked(traj, s, kin, cancelled, retime)
        if rejection is None or rejection.code != "joint_limits":
            return full, rejection
        # the other of the two equal grasps of a parallel gripper (module docstring), the one
        # that turns the wrist less first
        turned = [alt for alt in (half_turned(traj, sign) for sign in (1.0, -1.0)) if alt is not None]
        for alt in sorted(turned, key=_turning):
            full_alt, rejection_alt = self._checked(alt, s, kin, cancelled, retime)
            if rejection_alt is None:
                log.info("%s; the hand takes its grasp half a turn round instead", rejection)
                return full_alt, None
        if turned:
            rejection = Rejection(
                rejection.code,
                rejection.reason + " (and with the hand half a turn round for its grasp too)",
                rejection.time,
            )
        return full, rejection

    def _checked(
        self,
        traj: Trajectory,
        s: ArmState,
        kin: Any,
        cancelled: Callable[[], bool] | None,
        retime: bool = False,
    ) -> tuple[Trajectory, Rejection | None]:
        """``traj`` with its approach from ``s`` (slowed down where too fast with ``retime``) and
        its safety verdict.

        Retimed whole, approach included: the check splines the trajectory as it will run, and
        a spline's knots fall elsewhere once the approach is prepended. Retimed alone, a lift
        the prediction's own spline put at 1.4 m/s² came out at 3.19 m/s² in the checked one
        and the retimed request was refused as the first had been (the quick demo, seed 3)."""
        start_pose = traj.poses[0]
        dist = float(np.linalg.norm(start_pose[:3] - s.ee_pose[:3]))
        ang = float(quat_angle(start_pose[3:], s.ee_pose[3:]))
        full = traj
        if dist > APPROACH_TOLERANCE or ang > np.deg2rad(2.0):
            dur = max(1.0, 1.875 * dist / APPROACH_SPEED, 1.875 * ang / 0.5)
            approach = point_to_point(s.ee_pose, start_pose, dur, gripper=float(traj.gripper[0]))
            full = traj.prepend(approach)
        if retime:
            lim = self.limits
            full = retime_trajectory(
                full,
                lim.max_speed,
                lim.max_angular_speed,
                lim.max_acceleration,
                lim.max_angular_acceleration,
                cancelled=cancelled,
            )
        if full.duration > MAX_PREPARED_DURATION_S:
            return full, Rejection(
                "too_large",
                f"the trajectory would run {full.duration:.0f} s with its approach and retiming, "
                f"beyond the limit of {MAX_PREPARED_DURATION_S:g} s",
            )
        return full, check_trajectory(full, kin, s.q, self.limits, cancelled=cancelled)

    def prepare(
        self,
        t: ArrayLike,
        poses: ArrayLike,
        gripper: ArrayLike | None = None,
        commander: str | None = None,
        execution_id: str | None = None,
        retime: bool = False,
        start: ArmState | None = None,
        kinematics: Any = None,
        cancelled: Callable[[], bool] | None = None,
        check_size: bool = True,
    ) -> PreparedExecution:
        """Check a trajectory from ``start`` (default: the arm now) and tabulate its reference;
        raises :class:`ExecutionRejected`. Touches nothing of the robot when ``start`` and
        ``kinematics`` are given, so it may run in a worker thread; the hard limits (points,
        duration, bytes: :func:`services.robot.safety.check_request_size`) come first, then
        the trajectory's own validity (finite, unit quaternions, increasing time). A caller
        that checked the request's size already passes ``check_size=False`` with the arrays it
        derived from it (a retimed prediction may have more points than were sent)."""
        too_big = check_request_size(t, poses, gripper) if check_size else None
        if too_big is not None:
            raise ExecutionRejected(too_big)
        try:
            traj = Trajectory.from_arrays(t, poses, gripper)
        except TrajectoryError as exc:
            raise ExecutionRejected(Rejection("malformed", str(exc))) from None
        s = self.driver.state() if start is None else start
        full, rejection = self.validate(
            traj, start=s, kinematics=kinematics, cancelled=cancelled, retime=retime
        )
        if rejection is not None:
            raise ExecutionRejected(rejection)
        return PreparedExecution(
            id=execution_id or uuid.uuid4().hex[:12],
            trajectory=full,
            sampler=TrajectorySampler(full, dt=self.driver.dt),
            commander=commander,
            q_start=np.asarray(s.q, float).copy(),
            ee_start=np.asarray(s.ee_pose, float).copy(),
        )
