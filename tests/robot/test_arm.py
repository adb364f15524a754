"""Execution, safety checks, stop / e-stop, lost commander and stale targets, in simulated time."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot.arm import ExecutionRejected, RobotError
from services.robot.trajectory import point_to_point, straight_line
from services.sim.world import home_pose, top_down_quat
from tests.robot.conftest import ee_speed


def _line(a: list[float], b: list[float], speed: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
    tr = straight_line(np.r_[a, top_down_quat()], np.r_[b, top_down_quat()], speed)
    return tr.t, tr.poses


def test_execution_tracks_and_completes(sim) -> None:  # type: ignore[no-untyped-def]
    world, drv, robot = sim
    t, poses = _line([0.5, 0.0, 0.45], [0.5, 0.25, 0.35])
    ex_id = robot.execute(
        t, poses, np.r_[np.ones(len(t) // 2), np.zeros(len(t) - len(t) // 2)], commander="cli"
    )
    assert robot.mode == "executing"
    while robot.mode == "executing":
        robot.step()
    res = robot.last_result
    assert res is not None and res.execution_id == ex_id and res.ok and res.reason == "completed"
    assert res.rms_error < 0.002 and res.final_error < 0.002
    assert np.linalg.norm(drv.state().ee_pose[:3] - [0.5, 0.25, 0.35]) < 0.002
    assert drv.state().gripper_command == 0.0  # the gripper followed the trajectory's second half
    kinds = [e.kind for e in robot.events]
    assert kinds.count("progress") >= 10 and "execution_finished" in kinds


@pytest.mark.parametrize(
    ("a", "b", "speed", "code"),
    [
        ([0.5, 0.0, 0.45], [1.2, 0.0, 0.45], 0.15, "workspace"),  # 1.2 m out: outside the box
        ([0.5, 0.0, 0.45], [0.5, 0.0, -0.02], 0.15, "table"),  # into the table
        ([0.5, -0.2, 0.45], [0.5, 0.2, 0.45], 0.9, "speed"),  # 0.9 m/s > 0.5 m/s
        ([0.5, 0.0, 0.45], [0.85, 0.0, 0.75], 0.15, "reach"),  # beyond what the arm reaches
    ],
)
def test_unsafe_trajectories_are_rejected_before_any_motion(sim, a, b, speed, code) -> None:  # type: ignore[no-untyped-def]
    world, drv, robot = sim
    q0 = world.q()
    t, poses = _line(a, b, speed)
    with pytest.raises(ExecutionRejected) as info:
        robot.execute(t, poses)
    assert info.value.rejection.code == code, str(info.value)
    assert robot.mode == "hold"
    robot.run_for(0.1)
    assert np.allclose(world.q(), q0, atol=2e-3)  # nothing moved


def test_too_fast_rotation_and_joint_limits_are_rejected(sim) -> None:  # type: ignore[no-untyped-def]
    world, drv, robot = sim
    start = home_pose()
    spun = np.r_[start[:3], top_down_quat(np.pi / 2 + 2.5)]
    tr = point_to_point(start, spun, duration=0.5)
    with pytest.raises(ExecutionRejected) as info:
        robot.execute(tr.t, tr.poses)
    assert info.value.rejection.code == "angular_speed"
    # a slow 178° turn of the wrist: joint 7 would pass its ±175° limit
    tr = point_to_point(start, np.r_[start[:3], top_down_quat(np.pi / 2 + 3.1)], duration=12.0)
    with pytest.raises(ExecutionRejected) as info:
        robot.execute(tr.t, tr.poses)
    assert info.value.rejection.code == "joint_limits", str(info.value)


def test_malformed_trajectories_fail_clearly(sim) -> None:  # type: ignore[no-untyped-def]
    _, _, robot = sim
    t, poses = _line([0.5, 0.0, 0.45], [0.5, 0.1, 0.45])
    bad = poses.copy()
    bad[3, 0] = np.nan
    for args, msg in [((t, bad), "NaN"), ((t[::-1], poses), "increase"), ((t, poses[:, :6]), "(N, 7)")]:
        with pytest.raises(ExecutionRejected, match="malformed") as info:
            robot.execute(*args)
        assert msg in str(info.value)


def test_estop_halts_within_10ms_and_refuses_commands(sim) -> None:  # type: ignore[no-untyped-def]
    world, drv, robot = sim
    t, poses = _line([0.5, -0.2, 0.4], [0.5, 0.25, 0.4], speed=0.3)
    robot.execute(t, poses)
    while ee_speed(drv) < 0.25:
        robot.step()
    t_stop = drv.time
    robot.estop("test")
    while drv.time - t_stop < 0.010 - 1e-9:
        robot.step()
    assert ee_speed(drv) < 0.002, f"still moving at {ee_speed(drv) * 1000:.1f} mm/s after 10 ms"
    assert robot.mode == "estop" and robot.last_result is not None and robot.last_result.reason == "estop"
    p = drv.state().ee_pose[:3].copy()
    robot.run_for(0.5)
    assert np.linalg.norm(drv.state().ee_pose[:3] - p) < 0.001  # stays put on the brakes
    with pytest.raises(ExecutionRejected, match="estop"):
        robot.execute(t, poses)
    with pytest.raises(RobotError):
        robot.set_mode("zero_gravity")
    robot.reset_estop()
    assert robot.mode == "hold"


def test_stop_halts_within_10ms_then_holds(sim) -> None:  # type: ignore[no-untyped-def]
    world, drv, robot = sim
    t, poses = _line([0.5, -0.2, 0.4], [0.5, 0.25, 0.4], speed=0.3)
    robot.execute(t, poses)
    while ee_speed(drv) < 0.25:
        robot.step()
    t_stop = drv.time
    robot.stop()
    while drv.time - t_stop < 0.010 - 1e-9:
        robot.step()
    assert ee_speed(drv) < 0.002
    robot.run_for(0.3)
    p = drv.state().ee_pose[:3].copy()
    robot.run_for(1.0)
    assert robot.mode == "hold" and not drv.state().brakes
    assert np.linalg.norm(drv.state().ee_pose[:3] - p) < 0.001
    assert robot.last_result is not None and robot.last_result.reason == "stopped"


def test_lost_commander_aborts_and_holds_but_others_do_not(sim) -> None:  # type: ignore[no-untyped-def]
    world, drv, robot = sim
    t, poses = _line([0.5, -0.2, 0.4], [0.5, 0.25, 0.4], speed=0.2)
    robot.execute(t, poses, commander="agent-1")
    robot.run_for(1.5)
    assert not robot.commander_lost("someone-else")
    assert robot.mode == "executing"
    assert robot.commander_lost("agent-1")
    assert robot.mode == "hold" and robot.last_result is not None
    assert robot.last_result.reason == "commander lost"
    robot.run_for(0.6)
    p = drv.state().ee_pose[:3].copy()
    robot.run_for(1.0)
    assert np.linalg.norm(drv.state().ee_pose[:3] - p) < 0.001  # holding, not continuing the path


def test_stale_streamed_targets_make_the_robot_hold(sim) -> None:  # type: ignore[no-untyped-def]
    world, drv, robot = sim
    p = drv.state().ee_pose.copy()
    for k in range(50):  # 10 cm/s of streamed targets for 0.5 s
        target = p.copy()
        target[1] += 0.001 * k
        robot.stream_target(target, commander="teleop")
        robot.run_for(0.01)
    assert robot.mode == "streaming"
    robot.run_for(robot.stale_after + 0.05)
    assert robot.mode == "hold"
    assert any(e.kind == "mode" and e.data["reason"] == "stale targets" for e in robot.events)
    with pytest.raises(RobotError, match="outside the workspace"):
        robot.stream_target([2.0, 0.0, 0.3, 0, 0, 0, 1])
    # a stream whose commander disappears holds at once, before the targets go stale
    robot.stream_target(drv.state().ee_pose, commander="teleop")
    assert robot.mode == "streaming"
    assert robot.commander_lost("teleop") and robot.mode == "hold"


def test_demonstration_controls_pause_resume_cancel(sim) -> None:  # type: ignore[no-untyped-def]
    world, drv, robot = sim
    robot.start_demonstration("grasp_and_place", world.object_poses(), ground_truth=True)
    assert robot.mode == "zero_gravity"
    robot.run_for(0.5)
    robot.pause_demonstration(True)
    robot.run_for(0.3)
    robot.pause_demonstration(False)
    robot.run_for(0.5)
    demo = robot.stop_demonstration()
    assert demo is not None and robot.mode == "hold"
    assert abs(len(demo.t) - 100) <= 2  # 1.0 s recorded, the 0.3 s pause left out
    assert np.allclose(np.diff(demo.t), 0.01)
    robot.start_demonstration("grasp_and_place", world.object_poses(), ground_truth=True)
    robot.run_for(0.2)
    assert robot.stop_demonstration(cancel=True) is None
    assert [e.kind for e in robot.events if e.kind.startswith("demo_")][-2:] == [
        "demo_started",
        "demo_cancelled",
    ]
    with pytest.raises(RobotError, match="no demonstration"):
        robot.pause_demonstration(True)
    with pytest.raises(RobotError, match="0..1"):
        robot.set_gripper(float("nan"))


def test_retime_slows_a_too_fast_trajectory_down_locally_instead_of_rejecting(sim) -> None:  # type: ignore[no-untyped-def]
    from services.robot.trajectory import TrajectorySampler, retime

    world, drv, robot = sim
    # a path that dwells, then hops 0.4 m in 0.4 s (1.9 m/s peak), then dwells again
    slow1 = np.linspace(0.0, 2.0, 21)
    hop = np.linspace(2.0, 2.4, 5)[1:]
    slow2 = np.linspace(2.4, 4.4, 21)[1:]
    t = np.r_[slow1, hop, slow2]
    y = np.r_[np.linspace(-0.2, -0.19, 21), np.linspace(-0.19, 0.21, 5)[1:], np.linspace(0.21, 0.22, 21)[1:]]
    poses = np.array([[0.5, yy, 0.4, *top_down_quat()] for yy in y])
    grip = (t < 3.0).astype(float)
    with pytest.raises(ExecutionRejected, match="speed"):
        robot.execute(t, poses, grip)
    from services.robot.trajectory import Trajectory

    rt = retime(Trajectory.from_arrays(t, poses, grip), 0.5, 2.0, 3.0)
    s = TrajectorySampler(rt)
    ts, pos, vel, acc = s.dense(0.01)
    assert np.max(np.linalg.norm(vel, axis=1)) <= 0.5 and np.max(np.linalg.norm(acc, axis=1)) <= 3.0
    assert rt.duration > t[-1] + 0.5  # the hop took longer ...
    assert rt.duration < t[-1] + 6.0  # ... but the slow parts kept their pace
    assert np.allclose(rt.poses[0], poses[0]) and np.allclose(rt.poses[-1], poses[-1], atol=1e-9)
    assert np.all(np.diff(rt.gripper) <= 0) and rt.gripper[0] == 1 and rt.gripper[-1] == 0  # same switch
    ex = robot.execute(t, poses, grip, retime=True)
    while robot.mode == "executing":
        robot.step()
    res = robot.last_result
    assert res is not None and res.execution_id == ex and res.ok and res.rms_error < 0.002
    assert np.linalg.norm(drv.state().ee_pose[:3] - poses[-1, :3]) < 0.002


# -- issue 11: non-finite references, huge coordinates, non-unit quaternions -----------------


@pytest.mark.parametrize(
    ("bad", "what"),
    [
        ((3, 0, 1e308), "x = 1e+308"),  # finite, but the spline through it overflows to NaN
        ((3, 1, -1e300), "y = -1e+300"),
        ((3, 2, np.nan), "NaN"),
        ((3, 0, np.inf), "NaN or infinite"),
        ((3, 6, 1.5), "not a unit quaternion"),  # norm 1.58
        ((3, 3, 0.3), "not a unit quaternion"),
    ],
)
def test_non_finite_or_malformed_poses_are_refused_first(sim, bad, what) -> None:  # type: ignore[no-untyped-def]
    _, _, robot = sim
    t, poses = _line([0.5, 0.0, 0.45], [0.5, 0.1, 0.45])
    i, j, value = bad
    poses = poses.copy()
    poses[i, j] = value
    with pytest.raises(ExecutionRejected) as info:
        robot.execute(t, poses)
    assert info.value.rejection.code == "malformed", str(info.value)
    assert what in info.value.rejection.reason
    assert robot.mode == "hold"


def test_a_slightly_off_unit_quaternion_is_normalised_not_refused(sim) -> None:  # type: ignore[no-untyped-def]
    _, _, robot = sim
    t, poses = _line([0.5, 0.0, 0.45], [0.5, 0.1, 0.45])
    poses = np.round(poses, 4)  # a file written with 4 decimals: norms 1 ± 1e-4
    robot.execute(t, poses, commander="cli")
    assert robot.mode == "executing"


@pytest.mark.parametrize("step", [1, 10])  # dense (100 Hz, knotted) and sparse input
def test_a_non_finite_reference_is_refused_by_the_safety_check_itself(sim, step) -> None:  # type: ignore[no-untyped-def]
    """Below the input checks: a reference that is not finite anywhere is ``not_finite``, never
    passed by the table, workspace, reach or speed comparisons (NaN compares false)."""
    from services.robot.safety import check_trajectory
    from services.robot.trajectory import Trajectory

    _, drv, _ = sim
    t, poses = _line([0.5, 0.0, 0.45], [0.5, 0.1, 0.45])
    t, poses = t[::step], poses[::step].copy()
    poses[len(t) // 2, 0] = 1e308  # built directly, bypassing Trajectory.from_arrays
    with np.errstate(all="ignore"):
        rej = check_trajectory(Trajectory(t=t, poses=poses, gripper=np.ones(len(t))), drv, drv.state().q)
    assert rej is not None and rej.code == "not_finite", rej


def test_size_limits_are_checked_before_anything_else(sim) -> None:  # type: ignore[no-untyped-def]
    from services.robot import safety

    _, _, robot = sim
    n = safety.MAX_POINTS + 1
    poses = np.tile(np.r_[0.5, 0.0, 0.45, top_down_quat()], (n, 1))
    poses[5, 0] = np.nan  # also malformed: the limit is what is reported
    with pytest.raises(ExecutionRejected) as info:
        robot.execute(np.linspace(0, 10, n), poses)
    assert info.value.rejection.code == "too_large" and str(safety.MAX_POINTS) in info.value.rejection.reason
    with pytest.raises(ExecutionRejected) as info:
        robot.execute([0.0, 3600.0], poses[:2])  # the 2-pose, 1 h request
    assert info.value.rejection.code == "too_large" and "duration" in info.value.rejection.reason
