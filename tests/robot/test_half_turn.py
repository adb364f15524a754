"""A grasp the wrist cannot turn to is taken half a turn round (services.robot.preparation.half_turned).

A parallel gripper at yaw ψ and at ψ + π closes on the same two faces. A taught skill grasps at
one yaw in the object's frame; for some object yaws joint 7 cannot turn that far from where the
hand starts (the taught "put the can in the bowl" of tests/teach missed scenes so). These tests
measure that the robot then runs the other of the two equal grasps — the same motion of the
object — and only where that is the same motion (nothing held at the start).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from services.robot.arm import Robot
from services.robot.preparation import TURN_CLEARANCE, half_turned
from services.robot.safety import SafetyLimits, check_trajectory
from services.robot.trajectory import Trajectory, point_to_point
from services.sim.driver import MuJoCoDriver
from services.sim.world import World, home_pose, top_down_quat

#: a can standing at a yaw whose grasp across its 60 mm side (fingers along the can's y, yaw −75°)
#: is 165° round from the hand's start (yaw 90°, home), beyond joint 7's reach; the other of the
#: two equal grasps (105°) is 15° round. Set down 0.4 m away
CAN_XY, CAN_YAW, PLACE_XY = np.array([0.45, 0.2]), np.deg2rad(-165.0), np.array([0.5, -0.2])
GRASP_Z = 0.0635  # m: 20 mm below the can's top, as the taught path grasps


def pick_and_place(gripper_at_start: float = 1.0, pace: float = 1.0) -> Trajectory:
    """Home -> over the can -> down, close -> up -> over the place -> down, open -> up."""
    q = top_down_quat(CAN_YAW + np.pi / 2)
    above, grasp = np.r_[CAN_XY, 0.16, q], np.r_[CAN_XY, GRASP_Z, q]
    lift, over = np.r_[CAN_XY, 0.18, q], np.r_[PLACE_XY, 0.18, q]
    down = np.r_[PLACE_XY, GRASP_Z + 0.003, q]
    g0 = gripper_at_start
    segments = [
        (home_pose(), above, 4.0, g0),
        (above, grasp, 1.5, g0),
        (grasp, grasp, 0.8, 0.0),
        (grasp, lift, 1.2, 0.0),
        (lift, over, 2.5, 0.0),
        (over, down, 1.2, 0.0),
        (down, down, 0.8, 1.0),
        (down, over, 1.0, 1.0),
    ]
    t, poses, grip = [0.0], [home_pose()], [g0]
    for a, b, duration, g in segments:
        seg = point_to_point(a, b, duration * pace, rate=20.0)
        t += list(t[-1] + seg.t[1:])
        poses += list(seg.poses[1:])
        grip += [g] * (len(seg.t) - 1)
    return Trajectory.from_arrays(t, np.array(poses), np.array(grip))


@pytest.fixture()
def can_world() -> tuple[World, MuJoCoDriver, Robot]:
    yaw = Rotation.from_euler("z", CAN_YAW).as_quat()
    world = World(("potted_meat_can",), poses={"potted_meat_can": np.r_[CAN_XY, 0.0, yaw]})
    driver = MuJoCoDriver(world)
    return world, driver, Robot(driver)


def _relative_turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) taking orientations ``a`` to ``b``, in the hand's own axes."""
    return (Rotation.from_quat(a).inv() * Rotation.from_quat(b)).as_rotvec()


def test_the_other_of_the_two_equal_grasps_when_joint_7_cannot_turn(can_world) -> None:  # type: ignore[no-untyped-def]
    world, driver, robot = can_world
    traj = pick_and_place()
    as_planned = check_trajectory(traj, driver, world.q())
    assert as_planned is not None and as_planned.code == "joint_limits", as_planned
    assert "joint 7" in as_planned.reason
    full, rejection = robot.validate(traj)
    assert rejection is None
    assert len(full.t) == len(traj.t)  # starts where the arm is: no approach added
    np.testing.assert_allclose(full.poses[:, :3], traj.poses[:, :3], atol=1e-12)
    np.testing.assert_array_equal(full.gripper, traj.gripper)
    k = int(np.argmax(traj.gripper < 0.5))  # the grasp
    near = np.linalg.norm(traj.poses[: k + 1, :3] - traj.poses[k, :3], axis=1) < TURN_CLEARANCE
    turned = np.r_[near, np.ones(len(traj.t) - k - 1, bool)]  # from 10 cm before the grasp on
    rel = _relative_turn(traj.poses[turned, 3:], full.poses[turned, 3:])
    # half a turn about the hand's approach axis (z), the same everywhere: the same grasp, the
    # same carry of the can
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), np.pi, atol=1e-6)
    np.testing.assert_allclose(np.abs(rel[:, 2]), np.pi, atol=1e-6)
    # the hand's turn from the start to the grasp: 15° instead of 165°
    for trajectory, degrees in ((traj, 165.0), (full, 15.0)):
        start_to_grasp = _relative_turn(trajectory.poses[:1, 3:], trajectory.poses[k : k + 1, 3:])
        assert np.degrees(np.linalg.norm(start_to_grasp)) == pytest.approx(degrees, abs=0.5)
    # the check that passed is the robot's own, with its margin
    lim = SafetyLimits()
    assert check_trajectory(full, driver, world.q(), lim) is None


def test_no_half_turn_while_something_may_be_held(can_world) -> None:  # type: ignore[no-untyped-def]
    world, driver, robot = can_world
    # the same motion with the gripper closed from the start: whatever it holds would turn too
    holding = pick_and_place(gripper_at_start=0.0)
    assert half_turned(holding, 1.0) is None and half_turned(holding, -1.0) is None
    _, rejection = robot.validate(holding)
    assert rejection is not None and rejection.code == "joint_limits"
    assert "half a turn" not in rejection.reason  # nothing else was tried
    # a motion that never grasps (a turn of the wrist alone) is refused as it was
    start = home_pose()
    spin = point_to_point(start, np.r_[start[:3], top_down_quat(np.pi / 2 + 3.1)], duration=12.0)
    assert half_turned(spin, 1.0) is None
    assert robot.validate(spin)[1] is not None
    # too sparse to turn between two samples (a spline through a half-turn is undefined)
    sparse = pick_and_place()
    sparse = Trajectory.from_arrays(sparse.t[::40], sparse.poses[::40], sparse.gripper[::40])
    assert half_turned(sparse, 1.0) is None


def test_the_can_goes_where_the_plan_puts_it(can_world) -> None:  # type: ignore[no-untyped-def]
    world, driver, robot = can_world
    traj = pick_and_place(pace=0.7)
    robot.execute(traj.t, traj.poses, traj.gripper)
    while robot.mode == "executing":
        robot.step()
    result = robot.last_result
    assert result is not None and result.ok, result
    robot.run_for(0.5)
    can = world.object_pose("potted_meat_can")
    # set down where planned, upright, at the yaw it was picked at (the hand carried it unturned)
    assert np.linalg.norm(can[:2] - PLACE_XY) < 0.01, can
    assert abs(can[2]) < 0.005
    yaw = Rotation.from_quat(can[3:]).as_euler("xyz")
    assert np.degrees(np.abs(yaw[:2])).max() < 3.0
    assert np.degrees(abs((yaw[2] - CAN_YAW + np.pi) % (2 * np.pi) - np.pi)) < 5.0, np.degrees(yaw)
    # by the other grasp: the hand ends half a turn round from the planned last pose
    rel = _relative_turn(traj.poses[-1:, 3:], driver.state().ee_pose[None, 3:])[0]
    assert np.degrees(np.linalg.norm(rel)) == pytest.approx(180.0, abs=3.0)
