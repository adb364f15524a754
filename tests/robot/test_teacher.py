"""Kinesthetic teaching in simulation: the physics confirms the task happened."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot.arm import ExecutionRejected, Robot
from services.sim.driver import MuJoCoDriver
from services.sim.hand import SimulatedTeacher, Waypoint
from services.sim.layouts import lay_out
from services.sim.scenes import place_ring_in_gripper
from services.sim.task_paths import Variation, ring_grip_pose
from services.sim.teacher import (
    plan_task,
    random_task_scene,
    run_simulated_demonstration,
    run_tracker,
    task_objects,
    task_spec,
    task_success,
)
from services.sim.world import RING_SEAT, World
from shared.geometry import relative_pose


@pytest.mark.slow
def test_grasp_and_place_lifts_the_box_onto_the_can_in_19_of_20_random_scenes() -> None:
    world = World(("cracker_box", "master_chef_can"))
    driver = MuJoCoDriver(world)
    successes, details = 0, []
    for k in range(20):
        rng = np.random.default_rng(1000 + k)
        robot = Robot(driver)
        run = run_simulated_demonstration(world, driver, robot, "grasp_and_place", rng)
        successes += run.success
        details.append(f"{k}: {run.success} {run.detail}")
    print("\n".join(details))
    assert successes >= 19, "\n".join(details)


def test_a_demonstration_is_recorded_at_100hz_from_the_physics_and_varies() -> None:
    world = World(("cracker_box", "master_chef_can"))
    driver = MuJoCoDriver(world)
    runs = []
    for seed in (1, 2):
        robot = Robot(driver)
        rng = np.random.default_rng(seed)
        runs.append(run_simulated_demonstration(world, driver, robot, "grasp_and_place", rng))
    for run in runs:
        d = run.demo
        assert run.success, run.detail
        assert d.poses.shape == (len(d.t), 7) and d.q.shape == (len(d.t), 7) and d.gripper.shape == d.t.shape
        assert np.allclose(np.diff(d.t), 0.01, atol=1e-6)  # 100 Hz
        assert d.scene_ground_truth and set(d.scene) == {"cracker_box", "master_chef_can"}
        assert d.gripper[0] == 1.0 and d.gripper.min() == 0.0 and d.gripper[-1] == 1.0  # close, release
        assert d.gripper_width.min() > 0.06  # closed on the 72 mm box, not on air
        # the recorded motion is smooth physics: no jumps (< 5 mm per 10 ms sample)
        assert np.max(np.linalg.norm(np.diff(d.poses[:, :3], axis=0), axis=1)) < 0.005
        assert 0.002 < run.outcome.tracking_rms < 0.02  # the hand leads, the arm follows a few mm behind
        assert run.outcome.peak_force <= 40.0 + 1e-9
    # human-like variation: different durations and different paths
    assert abs(runs[0].demo.t[-1] - runs[1].demo.t[-1]) > 0.2


def test_unknown_task_and_missing_objects_fail_clearly() -> None:
    with pytest.raises(ValueError, match="unknown teaching task"):
        plan_task("juggle", {}, np.zeros(7), Variation())
    with pytest.raises(ValueError, match="needs"):
        plan_task("grasp_and_place", {"cracker_box": np.zeros(7)}, np.zeros(7), Variation())


@pytest.mark.slow
@pytest.mark.parametrize("task", ["grasp_and_pour", "insert_ring"])
def test_pour_and_ring_insertion_succeed_in_random_scenes(task: str) -> None:
    world = World(task_objects(task))
    driver = MuJoCoDriver(world)
    runs = [
        run_simulated_demonstration(world, driver, Robot(driver), task, np.random.default_rng(2000 + k))
        for k in range(6)
    ]
    details = "\n".join(f"{r.success} {r.detail}" for r in runs)
    print(details)
    assert sum(r.success for r in runs) >= 5, details


def test_the_ring_jams_on_the_pin_when_pushed_straight_in_and_the_two_stage_motion_seats_it() -> None:
    """Thesis 5.2.3: the pin, standing 8 mm into the seated ring's circle, must be pressed first.

    Pushed straight in at the seat's height the ring's face meets the pin's nose: the hand ends
    at its 40 N limit, jammed (in this model, forced at that limit, the ring can ride over the
    nose, so what is asserted is the jam, not that it can never get in). The two-stage motion
    from the same start seats it with well under half that force.
    """
    world = World(task_objects("insert_ring"))
    driver = MuJoCoDriver(world)
    robot = Robot(driver)
    scene = random_task_scene(world, "insert_ring", np.random.default_rng(7))
    unit = scene["ring_measurement_unit"]
    place_ring_in_gripper(world, robot, unit)
    robot.set_mode("zero_gravity")
    teacher = SimulatedTeacher(robot, driver)
    teacher.guide([Waypoint(ring_grip_pose(unit, RING_SEAT + np.array([-0.10, 0.0, 0.0])), 2.0)])
    line_up = teacher.guide([Waypoint(ring_grip_pose(unit, RING_SEAT + np.array([-0.025, 0.0, 0.0])), 1.2)])
    push = teacher.guide([Waypoint(ring_grip_pose(unit, RING_SEAT), 1.4)])
    assert push.peak_force > 35.0, push  # jammed against the pin's nose at the hand's limit
    assert line_up.peak_force > 15.0, line_up  # the nose already stops the ring's face
    face_x = relative_pose(unit, world.object_pose("bearing_ring"))[0]  # ring frame origin: its face
    assert face_x < 0.0, f"the ring's front face reached unit x {face_x * 1000:.1f} mm"
    ok, detail = task_success(world, "insert_ring", scene)
    assert not ok, detail
    # while the two-stage motion from the same start seats it on all three points
    robot = Robot(driver)
    run = run_simulated_demonstration(
        world, driver, robot, "insert_ring", np.random.default_rng(7), scene=scene
    )
    assert run.success, run.detail
    assert run.outcome.peak_force < 20.0, run.outcome


@pytest.mark.slow
def test_executing_a_recorded_demonstration_redoes_the_task_through_the_safety_checks() -> None:
    world = World(task_objects("grasp_and_place"))
    driver = MuJoCoDriver(world)
    for seed in (300, 301):
        run = run_simulated_demonstration(
            world, driver, Robot(driver), "grasp_and_place", np.random.default_rng(seed)
        )
        assert run.success, run.detail
        world.reset_arm()
        world.place(run.scene)
        world.settle(0.3)
        robot = Robot(driver)
        robot.execute(run.demo.t, run.demo.poses, run.demo.gripper, commander="test")  # passes every check
        # the box's largest lift, tracked every control cycle
        tracker, feed = run_tracker(world, task_spec("grasp_and_place").judge_set(), extra=("cracker_box",))
        while robot.mode == "executing":
            robot.step()
            feed()
        robot.run_for(0.5)
        assert robot.last_result is not None and robot.last_result.ok, robot.last_result
        assert robot.last_result.rms_error < 0.006  # a held 0.41 kg box sags ~5 mm at 750 N/m
        ok, detail = task_success(world, "grasp_and_place", run.scene, tracker)
        assert ok, detail


@pytest.mark.slow
@pytest.mark.parametrize(
    ("task", "names"),
    [("grasp_and_place", ("cracker_box", "master_chef_can")), ("insert_ring", ("ring_measurement_unit",))],
)
def test_a_skill_learned_from_five_teacher_demonstrations_works_in_new_scenes(
    task: str, names: tuple[str, ...]
) -> None:
    """End to end without the bus: teacher demos → TP-KMP (task frames) → execute (retimed)."""
    from services.skills.tpkmp import TPKMP
    from services.skills.tpkmp import Demonstration as SkillDemo
    from shared.objects import task_frame

    world = World(task_objects(task))
    driver = MuJoCoDriver(world)
    demos = []
    for k in range(5):
        run = run_simulated_demonstration(world, driver, Robot(driver), task, np.random.default_rng(10 + k))
        frames = np.stack([task_frame(n, run.scene[n]) for n in names])
        demos.append(SkillDemo.create(run.demo.t, run.demo.poses, frames, run.demo.gripper, names))
    model = TPKMP().fit(demos)
    results: list[tuple[bool, str]] = []
    refused: list[str] = []
    judged = task_spec(task).judge_set("demonstration")
    for k in range(6):
        # new scenes inside what the arm can reach for the task (services.sim.layouts); the
        # ring held as just picked up, from a wider range than taught
        robot = Robot(driver)
        layout = "ring_in_gripper" if task == "insert_ring" else "box_can"
        scene = lay_out(world, robot, layout, np.random.default_rng(900 + k))
        pred = model.predict(np.stack([task_frame(n, scene[n]) for n in names]))
        try:
            robot.execute(pred.t, pred.poses, pred.gripper, retime=True)
        except ExecutionRejected as exc:  # refused before any motion: counted, never executed
            refused.append(str(exc.rejection))
            continue
        # the largest lift of the first task object, tracked every control cycle
        tracker, feed = run_tracker(world, judged, extra=task_objects(task)[:1])
        while robot.mode == "executing":
            robot.step()
            feed()
        robot.run_for(0.5)
        results.append(task_success(world, task, scene, tracker))
    # measured with these seeds: grasp-and-place 5 of 6 (one refused: an end of the retreat at
    # the reach limit), insert-ring 6 of 6; every trajectory the safety check let through did the task
    assert all(ok for ok, _ in results), results
    assert len(results) >= 5, refused


def test_estop_during_a_demonstration_stops_the_teacher_and_the_arm() -> None:
    from services.robot.arm import RobotError

    world = World(task_objects("grasp_and_place"))
    driver = MuJoCoDriver(world)
    robot = Robot(driver)

    def hit_estop_after_2s(r: Robot) -> None:
        if driver.time > 2.0 and r.mode != "estop":
            r.estop("test")

    with pytest.raises(RobotError, match="e-stop"):
        run_simulated_demonstration(
            world, driver, robot, "grasp_and_place", np.random.default_rng(4), on_cycle=hit_estop_after_2s
        )
    assert robot.mode == "estop"
    assert not np.any(world.data.xfrc_applied)  # the hand let go
    assert robot.stop_demonstration(cancel=True) is None
    p = driver.state().ee_pose[:3].copy()
    robot.run_for(1.0)
    assert np.linalg.norm(driver.state().ee_pose[:3] - p) < 0.001


def _box(x: float, y: float, yaw: float) -> np.ndarray:
    return np.array([x, y, 0.001, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def test_the_pour_grasp_approaches_the_same_face_in_the_box_task_frame() -> None:
    """Demonstrations must agree in the frame the skill is learned in: the hand always moves along
    the box task frame's −y, whatever the box's place or yaw, and the two equal-looking yaws
    (yaw, yaw + π) give the same approach; it never points back at the robot's base."""
    from services.sim.task_paths import pour_approach_direction
    from shared.geometry import quat_to_matrix
    from shared.objects import task_frame

    rng = np.random.default_rng(3)
    for _ in range(300):
        box = _box(rng.uniform(0.35, 0.7), rng.uniform(-0.35, 0.35), rng.uniform(-np.pi, np.pi))
        ay = pour_approach_direction(box)
        R = quat_to_matrix(task_frame("cracker_box", box)[3:])
        local = R.T @ np.r_[ay, 0.0]
        assert np.allclose(local, [0.0, -1.0, 0.0], atol=1e-9)
        assert ay[0] >= -1e-9
        flipped = box.copy()
        yaw = 2 * np.arctan2(box[5], box[6]) + np.pi
        flipped[3:] = [0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
        assert np.allclose(pour_approach_direction(flipped), ay, atol=1e-9)


def test_teacher_pour_scenes_grasp_the_face_towards_the_centre_line_within_measured_reach() -> None:
    from services.sim.task_paths import pour_approach_direction, pour_reachable

    world = World(task_objects("grasp_and_pour"))
    for k in range(8):
        scene = random_task_scene(world, "grasp_and_pour", np.random.default_rng(700 + k), demo_index=k)
        box = scene["cracker_box"]
        assert np.sign(box[1]) == (1.0 if k % 2 == 0 else -1.0)  # both sides in turn
        ay = pour_approach_direction(box)
        assert ay[1] * np.sign(box[1]) > 0.9  # the hand comes from the centre-line side
        assert pour_reachable(box)


def test_pour_reachability_rule_matches_the_safety_checks() -> None:
    """``pour_reachable`` is a measured boundary: just inside it the teacher's path (slowed down)
    passes every safety check from home; 5 cm nearer the base the elbow (joint 4) hits its limit."""
    from services.robot.safety import check_trajectory
    from services.robot.trajectory import Trajectory
    from services.sim.task_paths import POUR_REACH, pour_reachable
    from services.sim.world import home_pose

    world = World(task_objects("grasp_and_pour"))
    driver = MuJoCoDriver(world)
    world.reset_arm()
    q0 = world.q().copy()

    def check(box: np.ndarray) -> object:
        can = _box(box[0], box[1] + np.sign(box[1]) * 0.2, 0.0)
        wps = plan_task(
            "grasp_and_pour", {"cracker_box": box, "master_chef_can": can}, home_pose(), Variation()
        )
        t, poses, grip, g = [0.0], [home_pose()], [1.0], 1.0
        for w in wps:
            t.append(t[-1] + 3 * w.duration)
            poses.append(w.pose)
            grip.append(g)
            if w.gripper is not None:
                g = w.gripper
                t.append(t[-1] + 1.0)
                poses.append(w.pose)
                grip.append(g)
        return check_trajectory(Trajectory.from_arrays(t, np.array(poses), np.array(grip)), driver, q0)

    for side in (1.0, -1.0):
        for theta in (0.05, 0.4, 0.7):
            y = side * 0.08
            x_min = POUR_REACH["x0"] + POUR_REACH["per_rad"] * theta
            inside = _box(x_min + 0.005, y, -side * theta)
            assert pour_reachable(inside)
            assert check(inside) is None, (side, theta, check(inside))
            near = _box(x_min - 0.05, y, -side * theta)
            assert not pour_reachable(near)
            rej = check(near)
            assert rej is not None and rej.code == "joint_limits", (side, theta, rej)
    # the other face (the hand would come from outside, towards the centre line) was not measured
    assert not pour_reachable(_box(0.6, 0.1, 0.3))


@pytest.mark.parametrize("unit_yaw", [np.pi / 2 + 0.2, -np.pi / 2 - 0.3])
def test_ring_pick_pose_turns_into_the_side_grip_by_a_pure_90_degree_pitch(unit_yaw: float) -> None:
    from scipy.spatial.transform import Rotation

    from services.sim.task_paths import RING_START_LOCAL, ring_pick_pose
    from shared.geometry import quat_angle, quat_to_matrix

    unit = np.array(
        [0.55, 0.15 * np.sign(unit_yaw), 0.0, 0.0, 0.0, np.sin(unit_yaw / 2), np.cos(unit_yaw / 2)]
    )
    pick = ring_pick_pose(unit, (-0.20, 0.03), 0.13)
    grip = ring_grip_pose(unit, RING_START_LOCAL)
    Rp, Rg = quat_to_matrix(pick[3:]), quat_to_matrix(grip[3:])
    np.testing.assert_allclose(Rp[:, 0], Rg[:, 0], atol=1e-9)  # fingers close along the same line
    np.testing.assert_allclose(Rp[:, 2], [0.0, 0.0, -1.0], atol=1e-9)  # pointing down
    assert np.degrees(quat_angle(pick[3:], grip[3:])) == pytest.approx(90.0, abs=1e-6)
    turn = Rotation.from_matrix(Rp.T @ Rg).as_rotvec()  # in the hand's frame: about its x only
    np.testing.assert_allclose(turn, [np.pi / 2, 0.0, 0.0], atol=1e-9)
    # where: the seat plus the offset in the unit's frame, at the asked height above the table
    c, s = np.cos(unit_yaw), np.sin(unit_yaw)
    off = RING_SEAT[:2] + np.array([-0.20, 0.03])
    np.testing.assert_allclose(
        pick[:3], [0.55 + c * off[0] - s * off[1], unit[1] + s * off[0] + c * off[1], 0.13]
    )
    # yaw turns the hand about the vertical from there, still pointing down
    turned = ring_pick_pose(unit, (-0.20, 0.03), 0.13, yaw=0.7)
    Rt = quat_to_matrix(turned[3:])
    assert np.degrees(np.arccos(np.clip(Rt[:, 0] @ Rp[:, 0], -1, 1))) == pytest.approx(
        np.degrees(0.7), abs=1e-6
    )
    assert np.cross(Rp[:, 0], Rt[:, 0])[2] > 0  # counter-clockwise seen from above
    np.testing.assert_allclose(Rt[:, 2], [0.0, 0.0, -1.0], atol=1e-9)
    np.testing.assert_allclose(turned[:3], pick[:3], atol=1e-12)


def test_grip_configuration_is_inside_the_margin_and_reaches_the_pose() -> None:
    from services.robot.kinematics import solve_ik
    from services.sim.scenes import START_JOINT_MARGIN, grip_configuration
    from services.sim.task_paths import ring_pick_pose
    from services.sim.world import HOME_Q
    from shared.geometry import quat_to_matrix

    world = World(("ring_measurement_unit",))
    driver = MuJoCoDriver(world)
    jl = driver.joint_limits
    for unit_yaw in (np.pi / 2 + 0.2, -np.pi / 2 - 0.3):
        unit = np.array(
            [0.55, 0.15 * np.sign(unit_yaw), 0.0, 0.0, 0.0, np.sin(unit_yaw / 2), np.cos(unit_yaw / 2)]
        )
        for yaw in (0.0, 0.9):
            ee = ring_pick_pose(unit, (-0.20, 0.03), 0.13, yaw)
            q = grip_configuration(driver, ee, HOME_Q)
            assert q is not None
            assert np.all(q > jl[:, 0] + START_JOINT_MARGIN) and np.all(q < jl[:, 1] - START_JOINT_MARGIN)
            pos, R, _ = driver.forward_kinematics(q)
            assert np.linalg.norm(pos - ee[:3]) < 0.001
            cos_err = (np.trace(R.T @ quat_to_matrix(ee[3:])) - 1) / 2
            assert np.degrees(np.arccos(np.clip(cos_err, -1, 1))) < 0.5
            # the nearest solution: no farther from where the arm is than the one found from there
            own = solve_ik(driver, ee, HOME_Q, iterations=300, respect_limits=True)
            if own.converged:
                assert np.linalg.norm(q - HOME_Q) <= np.linalg.norm(own.q - HOME_Q) + 1e-9
    # the margin decides: this pose's solution keeps 28° from every limit, none keeps 60°
    ee = ring_pick_pose(np.array([0.55, 0.15, 0.0, 0.0, 0.0, np.sin(0.8), np.cos(0.8)]), (-0.2, 0.0), 0.13)
    q = grip_configuration(driver, ee, HOME_Q, margin=np.deg2rad(20.0))
    assert (
        q is not None and np.all(q > jl[:, 0] + np.deg2rad(20.0)) and np.all(q < jl[:, 1] - np.deg2rad(20.0))
    )
    assert grip_configuration(driver, ee, HOME_Q, margin=np.deg2rad(60.0)) is None
    assert grip_configuration(driver, np.r_[1.4, 0.0, 0.3, ee[3:]], HOME_Q) is None  # out of reach
