"""The three thesis tasks' teacher paths are data (tasks/*.yaml, the path vocabulary) and give the
SAME waypoints as the measured planners they replace, for the same scene and the same variation.

The planners (``plan_grasp_and_place``, ``plan_grasp_and_pour``, ``plan_insert_ring``, formerly in
services/sim/task_paths.py) are kept here, verbatim, as the reference: the data path is compared
with them over 50 random scenes, hand starts and :class:`Variation` draws per task — poses to
1e-9, durations, gripper actions, settle, dwell and bulge. Because the waypoints are the same,
the demonstrations and eval figures these tasks were measured with are unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from services.sim.hand import Waypoint
from services.sim.task_paths import (
    Variation,
    _bulge,
    _pose,
    _yaw_of,
    pour_approach_direction,
    ring_grip_pose,
    ring_pick_pose,
    side_quat,
)
from services.sim.teacher import plan_task
from services.sim.world import RING_SEAT, TABLE_Z, grasp_yaw, home_pose, top_down_quat
from shared import objects as catalogue

FloatArray = NDArray[np.float64]

# -- the reference: the measured planners as they were --------------------------------------------
TOP_GRASP_DEPTH = 0.010
RING_HOLD_S = 9.0


def plan_grasp_and_place(scene: Mapping[str, FloatArray], start: FloatArray, v: Variation) -> list[Waypoint]:
    box, can = scene["cracker_box"], scene["master_chef_can"]
    H = catalogue.get("cracker_box").size[2]
    can_h = catalogue.get("master_chef_can").size[2]
    yaw = grasp_yaw(_yaw_of(box) + v.yaw)
    q_grasp = top_down_quat(yaw)
    grasp_z = box[2] + H - TOP_GRASP_DEPTH + v.grasp_height
    above_box = _pose([box[0], box[1], box[2] + H + v.approach_height], q_grasp)
    grasp = _pose([box[0], box[1], grasp_z], q_grasp)
    carry_z = TABLE_Z + can_h + (grasp_z - box[2]) + 0.024 + v.approach_height * 0.5
    lift = _pose([box[0], box[1], carry_z], q_grasp)
    place_xy = can[:2] + np.asarray(v.place_offset)
    q_place = top_down_quat(yaw + v.carry_turn)
    over_can = _pose([place_xy[0], place_xy[1], carry_z], q_place)
    place = _pose([place_xy[0], place_xy[1], can[2] + can_h + (grasp_z - box[2]) + 0.006], q_place)
    retreat = _pose([place_xy[0], place_xy[1], carry_z + 0.05], q_place)
    return [
        Waypoint(above_box, 2.0, bulge=_bulge(start, above_box, v.bulge, v.bulge_dir)),
        Waypoint(grasp, 1.6, gripper=0.0, settle=True, dwell=0.6),
        Waypoint(lift, 1.4),
        Waypoint(over_can, 2.0, bulge=_bulge(lift, over_can, v.bulge, -v.bulge_dir)),
        Waypoint(place, 1.4, gripper=1.0, settle=True, dwell=0.5),
        Waypoint(retreat, 1.0),
    ]


def plan_grasp_and_pour(scene: Mapping[str, FloatArray], start: FloatArray, v: Variation) -> list[Waypoint]:
    box, can = scene["cracker_box"], scene["master_chef_can"]
    sx, sy, H = catalogue.get("cracker_box").size
    can_h = catalogue.get("master_chef_can").size[2]
    ay = pour_approach_direction(box)
    approach_yaw = float(np.arctan2(ay[1], ay[0])) + v.yaw
    q_side = side_quat(approach_yaw)
    grasp_z = box[2] + 0.62 * H + v.grasp_height
    depth = sy / 2 - 0.025
    centre = box[:2]
    grasp_xy = centre - ay * depth
    pre_xy = centre - ay * (sy / 2 + 0.07 + v.approach_height * 0.3)
    pre = _pose([pre_xy[0], pre_xy[1], grasp_z], q_side)
    grasp = _pose([grasp_xy[0], grasp_xy[1], grasp_z], q_side)
    lift_z = TABLE_Z + can_h + 0.07 + H * 0.4 + v.approach_height * 0.5
    lift = _pose([grasp_xy[0], grasp_xy[1], lift_z], q_side)
    over_xy = can[:2] + np.asarray(v.place_offset)
    over = _pose([over_xy[0], over_xy[1], lift_z], q_side)
    tilt_axis = np.array([ay[0], ay[1], 0.0])
    q_tilt = (Rotation.from_rotvec(tilt_axis * v.tilt) * Rotation.from_quat(q_side)).as_quat()
    tilted = _pose([over_xy[0], over_xy[1], lift_z + 0.02], q_tilt)
    back = _pose([over_xy[0], over_xy[1], lift_z], q_side)
    down = _pose([grasp_xy[0], grasp_xy[1], grasp_z + 0.004], q_side)
    retreat = _pose([pre_xy[0], pre_xy[1], grasp_z + 0.004], q_side)
    return [
        Waypoint(pre, 2.4, bulge=_bulge(start, pre, v.bulge, v.bulge_dir)),
        Waypoint(grasp, 1.6, gripper=0.0, settle=True, dwell=0.6),
        Waypoint(lift, 1.4),
        Waypoint(over, 2.0, bulge=_bulge(lift, over, v.bulge, -v.bulge_dir)),
        Waypoint(tilted, 1.8, dwell=0.6),
        Waypoint(back, 1.6),
        Waypoint(lift, 2.0),
        Waypoint(down, 1.4, dwell=0.4),
        Waypoint(down, 0.3, gripper=1.0, dwell=0.5),
        Waypoint(retreat, 1.2),
    ]


def plan_insert_ring(scene: Mapping[str, FloatArray], start: FloatArray, v: Variation) -> list[Waypoint]:
    unit = scene["ring_measurement_unit"]
    seat = RING_SEAT
    x1 = seat[0] - 0.022
    press_z = seat[2] - 0.012
    lifted = np.asarray(start, float).copy()
    lifted[2] += 0.05 + v.approach_height * 0.3
    far_local = [x1 - 0.07 - v.approach_height * 0.3, 0.0, seat[2] + 0.03 + v.approach_height * 0.2]
    far = ring_grip_pose(unit, far_local)
    pre = ring_pick_pose(unit, [far_local[0] - seat[0], 0.0], float(far[2] - TABLE_Z) + 0.10)
    hover = ring_grip_pose(unit, [x1, 0.0, seat[2] + 0.013])
    press = ring_grip_pose(unit, [x1, 0.0, press_z])
    slip = ring_grip_pose(unit, [seat[0], 0.0, press_z])
    seated = ring_grip_pose(unit, [seat[0], 0.0, seat[2] + 0.001])
    back = ring_grip_pose(unit, [seat[0] - 0.08, 0.0, seat[2] + 0.001])
    up = ring_grip_pose(unit, [seat[0] - 0.12, 0.0, seat[2] + 0.12])
    return [
        Waypoint(np.asarray(start, float).copy(), 0.3, dwell=RING_HOLD_S),
        Waypoint(lifted, 1.2),
        Waypoint(pre, 2.6, bulge=_bulge(lifted, pre, v.bulge, v.bulge_dir)),
        Waypoint(far, 2.8),
        Waypoint(hover, 1.4, settle=True),
        Waypoint(press, 1.2, settle=True),
        Waypoint(slip, 1.4, settle=True),
        Waypoint(seated, 0.8, gripper=1.0, settle=True, dwell=0.5),
        Waypoint(back, 1.0),
        Waypoint(up, 1.0),
    ]


# -- random scenes of the shape each task's sampler lays out ---------------------------------------
def _yaw_pose(x: float, y: float, z: float, yaw: float) -> FloatArray:
    return np.r_[x, y, z, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]


def _settled(pose: FloatArray, rng: np.random.Generator) -> FloatArray:
    """As an object that settled on the table: a few tenths of a mm off in z, tilted < 1°."""
    tilt = Rotation.from_rotvec(np.r_[rng.normal(0.0, 0.006, 2), 0.0])
    q = (tilt * Rotation.from_quat(pose[3:])).as_quat()
    return np.r_[pose[:2], pose[2] + rng.uniform(-3e-4, 3e-4), q]


def _hand_start(rng: np.random.Generator) -> FloatArray:
    home = home_pose()
    turn = Rotation.from_rotvec(rng.normal(0.0, 0.05, 3))
    return np.r_[home[:3] + rng.normal(0.0, 0.02, 3), (turn * Rotation.from_quat(home[3:])).as_quat()]


def place_scene(rng: np.random.Generator) -> tuple[dict[str, FloatArray], FloatArray]:
    box = _yaw_pose(rng.uniform(0.42, 0.68), rng.uniform(-0.3, 0.3), TABLE_Z, rng.uniform(-np.pi, np.pi))
    can = _yaw_pose(rng.uniform(0.42, 0.68), rng.uniform(-0.3, 0.3), TABLE_Z, rng.uniform(-np.pi, np.pi))
    return {"cracker_box": _settled(box, rng), "master_chef_can": _settled(can, rng)}, _hand_start(rng)


def pour_scene(rng: np.random.Generator) -> tuple[dict[str, FloatArray], FloatArray]:
    side = float(rng.choice([-1.0, 1.0]))
    # both signs of yaw near the canonical yaw's cut at 0 and π, so both faces of the box occur
    yaw = -side * rng.uniform(0.06, 0.40) + float(rng.choice([0.0, np.pi]))
    box = _yaw_pose(rng.uniform(0.45, 0.62), side * rng.uniform(0.06, 0.16), TABLE_Z + 0.001, yaw)
    can = _yaw_pose(
        rng.uniform(0.40, 0.68), side * rng.uniform(0.22, 0.36), TABLE_Z, rng.uniform(-np.pi, np.pi)
    )
    return {"cracker_box": _settled(box, rng), "master_chef_can": _settled(can, rng)}, _hand_start(rng)


def ring_scene(rng: np.random.Generator) -> tuple[dict[str, FloatArray], FloatArray]:
    side = float(rng.choice([-1.0, 1.0]))
    unit = _yaw_pose(
        rng.uniform(0.48, 0.60),
        side * rng.uniform(0.08, 0.22),
        TABLE_Z,
        side * np.pi / 2 + rng.uniform(-0.25, 0.25),
    )
    start = ring_pick_pose(
        unit,
        (rng.uniform(-0.24, -0.16), rng.uniform(-0.08, 0.08)),
        rng.uniform(0.10, 0.16),
        rng.uniform(-1.05, 1.05),
    )
    return {"ring_measurement_unit": unit}, start


Planner = Callable[[Mapping[str, FloatArray], FloatArray, Variation], list[Waypoint]]
CASES: dict[
    str, tuple[Planner, Callable[[np.random.Generator], tuple[dict[str, FloatArray], FloatArray]]]
] = {
    "grasp_and_place": (plan_grasp_and_place, place_scene),
    "grasp_and_pour": (plan_grasp_and_pour, pour_scene),
    "insert_ring": (plan_insert_ring, ring_scene),
}


@pytest.mark.parametrize("task", list(CASES))
def test_the_data_path_gives_the_planners_waypoints_over_50_scenes_and_variations(task: str) -> None:
    reference, draw_scene = CASES[task]
    rng = np.random.default_rng(sum(map(ord, task)))
    worst = 0.0
    for k in range(50):
        scene, start = draw_scene(rng)
        v = Variation() if k == 0 else Variation.draw(rng)  # the undrawn defaults, then 49 draws
        want, got = reference(scene, start, v), plan_task(task, scene, start, v)
        assert len(got) == len(want), (task, k)
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            where = f"{task} scene {k} waypoint {i}"
            np.testing.assert_allclose(g.pose, w.pose, rtol=0, atol=1e-9, err_msg=where)
            np.testing.assert_allclose(g.bulge, w.bulge, rtol=0, atol=1e-9, err_msg=where)
            assert (g.duration, g.gripper, g.settle, g.dwell) == (w.duration, w.gripper, w.settle, w.dwell), (
                where
            )
            worst = max(worst, float(np.max(np.abs(g.pose - w.pose))))
    print(f"{task}: largest difference {worst:.2e}")
