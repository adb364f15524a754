"""Kinesthetic teaching in simulation: the physics confirms the task happened."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot.arm import Robot
from services.robot.driver import MuJoCoDriver
from services.robot.teacher import Variation, plan_task, run_simulated_demonstration
from services.robot.world import World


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
