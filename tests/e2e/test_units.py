"""Task frames, trajectory timing and scene layouts (fast, no processes)."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot.timing import RETIME_SPEED, come_to_rest, prepare_execution
from shared import objects as catalogue


def _yaw_pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    return np.array([x, y, z, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def test_task_frame_is_the_top_centre_of_the_standing_box() -> None:
    f = catalogue.task_frame("cracker_box", _yaw_pose(0.5, 0.1, 0.0, 0.3))
    np.testing.assert_allclose(f[:3], [0.5, 0.1, 0.2134], atol=1e-9)
    # a box turned by 180° looks the same and gets the same frame
    g = catalogue.task_frame("cracker_box", _yaw_pose(0.5, 0.1, 0.0, 0.3 + np.pi))
    np.testing.assert_allclose(np.abs(g), np.abs(f), atol=1e-9)
    # an upright cylinder's yaw is not observable: always π/2 (x along the robot's y)
    c = catalogue.task_frame("master_chef_can_2", _yaw_pose(0.4, 0.0, 0.0, 1.1))
    h = np.sqrt(0.5)
    np.testing.assert_allclose(c, [0.4, 0.0, 0.1402, 0, 0, h, h], atol=1e-9)
    # the unit keeps its yaw (no symmetry)
    u = catalogue.task_frame("ring_measurement_unit", _yaw_pose(0.55, -0.2, 0.0, 1.2))
    unit_h = catalogue.get("ring_measurement_unit").size[2]
    assert abs(2 * np.arctan2(u[5], u[6]) - 1.2) < 1e-9 and abs(u[2] - unit_h) < 1e-9


def test_task_frame_of_a_ring_on_its_edge_sits_on_its_top() -> None:
    from scipy.spatial.transform import Rotation

    # ring axis (its frame z) along world y: standing on its edge, centre 30 mm up
    R = Rotation.from_euler("x", -90, degrees=True)
    centre = np.array([0.5, 0.0, catalogue.RING_OUTER_RADIUS])
    origin = centre - R.apply([0, 0, catalogue.RING_WIDTH / 2])
    f = catalogue.task_frame("bearing_ring", np.r_[origin, R.as_quat()])
    np.testing.assert_allclose(f[:3], [0.5, 0.0, 2 * catalogue.RING_OUTER_RADIUS], atol=1e-9)
    x_axis = Rotation.from_quat(f[3:]).apply([1, 0, 0])
    assert abs(x_axis @ [0, 1, 0]) < 1e-9  # across the diameter, perpendicular to the axis


def test_task_frame_rejects_bad_input() -> None:
    with pytest.raises(catalogue.UnknownObjectError, match="known objects"):
        catalogue.task_frame("teapot", _yaw_pose(0, 0, 0, 0))
    with pytest.raises(ValueError, match="7 finite"):
        catalogue.task_frame("cracker_box", [0, 0, np.nan, 0, 0, 0, 1])


def test_prepare_execution_keeps_the_path_and_respects_the_speed() -> None:
    t = np.linspace(0, 2.0, 101)
    x = 0.6 * (t / 2.0)  # 0.3 m/s, 0.6 m in 2 s: too fast for RETIME_SPEED with its ramps
    poses = np.zeros((101, 7))
    poses[:, 0] = x
    poses[:, 6] = 1.0
    t2, p2, _ = prepare_execution(t, poses, np.ones(101))
    v = np.diff(p2[:, 0]) / np.diff(t2)
    assert v.max() <= RETIME_SPEED * 1.05
    assert t2[-1] > t[-1]
    # the same path: along x only, from the start to the end (at rest there, not beyond)
    assert np.allclose(p2[:, 1:3], 0.0, atol=1e-9) and abs(p2[0, 0]) < 1e-9 and p2[-1, 0] >= 0.6 - 1e-6
    slow_t, _, _ = prepare_execution(t * 10, poses, np.ones(101))  # already slow: as long as before
    assert abs(slow_t[-1] - 20.0) < 0.5


def test_come_to_rest_brakes_a_moving_end() -> None:
    t = np.linspace(0, 1.0, 51)
    poses = np.zeros((51, 7))
    poses[:, 2] = 0.2 * t  # still rising at 0.2 m/s at the end
    poses[:, 6] = 1.0
    t2, p2, g2 = come_to_rest(t, poses, np.ones(51))
    assert len(t2) > len(t) and np.all(np.diff(t2) > 0) and len(g2) == len(t2)
    v_end = (p2[-1, 2] - p2[-2, 2]) / (t2[-1] - t2[-2])
    assert abs(v_end) < 0.02
    assert (
        abs(p2[-1, 2] - poses[-1, 2]) < 1e-9 and p2[:, 2].max() <= poses[-1, 2] + 1e-9
    )  # at rest at the end
    t3, p3, _ = prepare_execution(t, poses, np.ones(51))
    assert len(t3) == len(p3)


def test_layouts_are_new_random_scenes() -> None:
    from services.sim.layouts import LayoutError, lay_out
    from services.sim.world import World

    world = World(("cracker_box", "master_chef_can", "potted_meat_can"))
    a = lay_out(world, None, "box_cans", np.random.default_rng(1))
    b = lay_out(world, None, "box_cans", np.random.default_rng(2))
    assert set(a) == {"cracker_box", "master_chef_can", "potted_meat_can"}
    assert np.linalg.norm(a["cracker_box"][:2] - b["cracker_box"][:2]) > 1e-3
    for p in a.values():
        # inside the measured reachable area: 0.43–0.70 m from the base axis, |y| ≤ 0.40 m
        assert 0.425 < np.hypot(p[0], p[1]) < 0.705 and abs(p[1]) < 0.405 and abs(p[2]) < 0.01
    with pytest.raises(LayoutError, match="unknown layout"):
        lay_out(world, None, "moon", np.random.default_rng(0))
    with pytest.raises(LayoutError, match="does not hold"):
        lay_out(world, None, "ring_in_gripper", np.random.default_rng(0))


def test_box_layouts_cover_the_reachable_area_beyond_the_demonstrated_rectangle() -> None:
    """40 layouts: every object inside the measured reach; some beyond the teacher's x 0.42–0.68,
    y ±0.30 (nearer the base or further sideways), yaws all round."""
    from services.sim.layouts import PLACE_REACH_R, in_reach, reachable_scene
    from services.sim.world import World

    world = World(("cracker_box", "master_chef_can"))
    rng = np.random.default_rng(4)
    beyond, yaws = 0, []
    for _ in range(40):
        poses = reachable_scene(world, rng, ["cracker_box", "master_chef_can"])
        for p in poses.values():
            assert in_reach(p), p
            assert PLACE_REACH_R[0] - 0.005 < np.hypot(p[0], p[1]) < PLACE_REACH_R[1] + 0.005
            beyond += not (0.42 <= p[0] <= 0.68 and abs(p[1]) <= 0.30)
        yaws.append(2 * np.arctan2(poses["cracker_box"][5], poses["cracker_box"][6]))
    assert beyond >= 8
    assert np.ptp(np.mod(yaws, np.pi)) > 2.5


def test_pour_scenes_are_novel_reachable_and_keep_the_hand_corridor_free() -> None:
    from services.sim.layouts import in_reach, pour_scene
    from services.sim.scenes import _corridor_clear
    from services.sim.task_paths import pour_approach_direction, pour_reachable
    from services.sim.world import World

    world = World(("cracker_box", "master_chef_can", "potted_meat_can"))
    rng = np.random.default_rng(5)
    thetas, sides, beyond = [], set(), 0
    for _ in range(30):
        s = pour_scene(world, rng)
        box, can = s["cracker_box"], s["master_chef_can"]
        assert pour_reachable(box) and in_reach(box) and in_reach(can)
        assert _corridor_clear(box, can) and _corridor_clear(box, s["potted_meat_can"])
        assert abs(can[1]) > abs(box[1]) + 0.1  # the can beyond the box, away from the centre line
        ay = pour_approach_direction(box)
        thetas.append(np.degrees(np.arcsin(abs(ay[0]))))
        sides.add(float(np.sign(box[1])))
        # the teacher's boxes stood at x 0.45–0.62, |y| 0.06–0.16
        beyond += not (0.45 <= box[0] <= 0.62 and 0.06 <= abs(box[1]) <= 0.16)
    assert sides == {-1.0, 1.0}
    # the teacher turned the box 3.4°–23°; the evaluation goes beyond that
    assert max(thetas) > 25.0 and min(thetas) < 6.0
    assert beyond >= 8
