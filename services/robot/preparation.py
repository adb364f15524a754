"""Preparing an execution: the trajectory as it would run (with the approach from a start state),
its hard limits and safety verdict, and its tabulated reference.

A mixin of :class:`services.robot.arm.Robot` (split from it along this seam). Pure: with a start
state and a kinematics copy given it touches nothing of the robot, so it may run in a worker
thread or the preparer process.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from services.robot.driver import ArmState, RobotDriver
from services.robot.records import ExecutionRejected, PreparedExecution
from services.robot.safety import (
    MAX_PREPARED_DURATION_S,
    Rejection,
    SafetyLimits,
    check_request_size,
    check_trajectory,
)
from services.robot.trajectory import Trajectory, TrajectoryError, TrajectorySampler, point_to_point
from services.robot.trajectory import retime as retime_trajectory
from shared.geometry import quat_angle

APPROACH_SPEED = 0.10  # m/s of the automatic approach to a trajectory's first pose
APPROACH_TOLERANCE = 0.005  # m: closer than this, no approach segment is added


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
    ) -> tuple[Trajectory, Rejection | None]:
        """The trajectory as it would run (with an approach from ``start``, default: the arm now)
        and its safety verdict. ``kinematics`` (default: the driver) is what IK runs on; a thread
        other than the control loop passes a detached copy (:meth:`RobotDriver.kinematics`)."""
        s = self.driver.state() if start is None else start
        start_pose = traj.poses[0]
        dist = float(np.linalg.norm(start_pose[:3] - s.ee_pose[:3]))
        ang = float(quat_angle(start_pose[3:], s.ee_pose[3:]))
        full = traj
        if dist > APPROACH_TOLERANCE or ang > np.deg2rad(2.0):
            dur = max(1.0, 1.875 * dist / APPROACH_SPEED, 1.875 * ang / 0.5)
            approach = point_to_point(s.ee_pose, start_pose, dur, gripper=float(traj.gripper[0]))
            full = traj.prepend(approach)
        if full.duration > MAX_PREPARED_DURATION_S:
            return full, Rejection(
                "too_large",
                f"the trajectory would run {full.duration:.0f} s with its approach and retiming, "
                f"beyond the limit of {MAX_PREPARED_DURATION_S:g} s",
            )
        kin = self.driver if kinematics is None else kinematics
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
        if retime:
            lim = self.limits
            traj = retime_trajectory(
                traj,
                lim.max_speed,
                lim.max_angular_speed,
                lim.max_acceleration,
                lim.max_angular_acceleration,
                cancelled=cancelled,
            )
        s = self.driver.state() if start is None else start
        full, rejection = self.validate(traj, start=s, kinematics=kinematics, cancelled=cancelled)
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
