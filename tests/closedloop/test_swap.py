"""The robot takes a new reference while it executes: checked first, continuous, refused late or jumpy."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot.arm import ExecutionRejected, Robot
from services.robot.replan import blend_reference
from services.robot.safety import SafetyLimits
from services.robot.trajectory import Trajectory, point_to_point
from services.sim.driver import MuJoCoDriver
from services.sim.world import World


@pytest.fixture()
def moving() -> tuple[MuJoCoDriver, Robot, Trajectory, np.ndarray]:
    """The arm executing a 3 s minimum-jerk move of 20 cm, stepped to 1.0 s into it."""
    world = World(("cracker_box",), poses={"cracker_box": [0.55, -0.3, 0.0, 0, 0, 0, 1]})
    driver = MuJoCoDriver(world)
    robot = Robot(driver)
    start = driver.state().ee_pose.copy()
    end = start.copy()
    end[:3] += [0.0, 0.20, -0.05]
    traj = point_to_point(start, end, 3.0)
    robot.execute(traj.t, traj.poses, traj.gripper)
    while (robot.execution_time or 0.0) < 1.0:
        robot.step()
    return driver, robot, traj, end


def _shifted(robot: Robot, traj: Trajectory, shift: np.ndarray, t_switch: float, limits=None):
    phase = traj.t / traj.duration  # the move's own phase: the prediction is the trajectory itself
    new = traj.poses.copy()
    new[:, :3] += shift
    ref = robot.reference
    assert ref is not None
    return blend_reference(
        ref.traj, np.interp(ref.traj.t, traj.t, phase), t_switch, phase, traj.poses, new, limits
    )


def test_new_reference_is_taken_and_the_arm_ends_on_it(moving) -> None:
    driver, robot, traj, end = moving
    shift = np.array([0.03, 0.0, 0.02])
    tt = robot.execution_time
    assert tt is not None
    blend = _shifted(robot, traj, shift, tt)
    sampler = robot.prepare_reference(blend.trajectory, tt, window=blend.window)
    before = robot.reference.target(tt).position  # type: ignore[union-attr]
    robot.swap_reference(sampler, tt)
    assert np.linalg.norm(robot.reference.target(tt).position - before) < 2e-4  # type: ignore[union-attr]
    assert any(e.kind == "reference_replaced" for e in robot.events)
    errors = []
    while robot.mode == "executing":
        robot.step()
        t = robot.execution_time
        if t is not None:
            errors.append(np.linalg.norm(robot.reference.target(t).position - driver.state().ee_pose[:3]))  # type: ignore[union-attr]
    assert robot.last_result is not None and robot.last_result.ok, robot.last_result
    final = driver.state().ee_pose[:3]
    assert np.linalg.norm(final - (end[:3] + shift)) < 0.003  # within 3 mm of the new end
    assert max(errors) < 0.02  # tracked throughout the switch (no jump for the impedance to chase)


def test_a_new_reference_that_jumps_or_comes_late_is_refused(moving) -> None:
    _driver, robot, traj, _end = moving
    tt = robot.execution_time
    assert tt is not None
    jumpy = Trajectory(
        t=robot.reference.traj.t.copy(),
        poses=robot.reference.traj.poses.copy(),  # type: ignore[union-attr]
        gripper=robot.reference.traj.gripper.copy(),
    )  # type: ignore[union-attr]
    jumpy.poses[:, 2] += 0.01
    with pytest.raises(ExecutionRejected, match="moved: the new reference is 10.0 mm"):
        robot.prepare_reference(jumpy, tt)
    blend = _shifted(robot, traj, np.array([0.03, 0.0, 0.0]), tt)
    sampler = robot.prepare_reference(blend.trajectory, tt, window=blend.window)
    for _ in range(20):  # 20 control cycles pass before the swap
        robot.step()
    with pytest.raises(ExecutionRejected, match="expired"):
        robot.swap_reference(sampler, tt)
    # blended for looser limits than the arm's, into the table: its safety checks refuse it
    loose = SafetyLimits(max_speed=10.0, max_acceleration=100.0)
    far = _shifted(robot, traj, np.array([0.0, 0.0, -0.6]), robot.execution_time or 0.0, loose)
    with pytest.raises(ExecutionRejected, match="table"):
        robot.prepare_reference(far.trajectory, robot.execution_time or 0.0, window=far.window)
