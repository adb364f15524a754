"""The layouts the robot node serves (``services/sim/layouts.py``; the evaluation re-exports them)."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot.arm import Robot
from services.sim.driver import MuJoCoDriver
from services.sim.layouts import LayoutError, lay_out
from services.sim.world import World


def _fresh() -> tuple[World, Robot]:
    world = World(("cracker_box", "master_chef_can", "potted_meat_can"))
    return world, Robot(MuJoCoDriver(world))


def test_unknown_or_impossible_layouts_are_refused() -> None:
    world, robot = _fresh()
    with pytest.raises(LayoutError, match="unknown layout"):
        lay_out(world, robot, "pyramid", np.random.default_rng(0))
    with pytest.raises(LayoutError, match="needs"):
        lay_out(world, robot, "ring", np.random.default_rng(0))  # no ring in this world


def test_ring_layout_lays_the_ring_flat_on_its_holder_clear_of_the_unit() -> None:
    from services.sim.layouts import HOLDER_GAP, PLACE_REACH_R
    from shared import objects as catalogue
    from shared.geometry import quat_to_matrix

    world = World(("ring_measurement_unit", "bearing_ring", "ring_holder"))
    robot = Robot(MuJoCoDriver(world))
    sx, sy, _ = catalogue.get("ring_measurement_unit").size
    unit_r = 0.5 * float(np.hypot(sx, sy))
    holders = []
    for seed in range(10):
        poses = lay_out(world, robot, "ring", np.random.default_rng(seed))
        assert sorted(poses) == ["bearing_ring", "ring_holder", "ring_measurement_unit"]
        world.settle(1.0)
        ring, holder, unit = (
            world.object_pose(n) for n in ("bearing_ring", "ring_holder", "ring_measurement_unit")
        )
        # resting on the post's top, on its axis, flat (ring frame origin: its bottom face centre)
        assert abs(ring[2] - (holder[2] + catalogue.HOLDER_HEIGHT)) < 0.001, (seed, ring, holder)
        assert np.hypot(*(ring[:2] - holder[:2])) < 0.003, seed
        assert quat_to_matrix(ring[3:])[2, 2] > np.cos(np.deg2rad(2.0)), seed
        # nothing moved while it settled: the returned poses are the resting ones
        assert np.linalg.norm(poses["bearing_ring"][:3] - ring[:3]) < 0.0005
        r = float(np.hypot(holder[0], holder[1]))
        assert PLACE_REACH_R[0] <= r <= PLACE_REACH_R[1], (seed, r)
        assert np.hypot(*(holder[:2] - unit[:2])) >= unit_r + HOLDER_GAP - 1e-6, seed
        assert robot.mode == "hold"
        holders.append(holder[:2])
    assert len({tuple(np.round(h, 3)) for h in holders}) == 10  # new places every time


def test_ring_in_gripper_layout_holds_the_ring_flat_with_the_gripper_down() -> None:
    from shared import objects as catalogue
    from shared.geometry import quat_to_matrix

    world = World(("ring_measurement_unit", "bearing_ring"))
    robot = Robot(MuJoCoDriver(world))
    for seed in range(3):
        lay_out(world, robot, "ring_in_gripper", np.random.default_rng(seed))
        robot.run_for(1.0)  # held: neither the hand nor the ring sags
        ee = world.ee_pose()
        ring = world.object_pose("bearing_ring")
        R_ring = quat_to_matrix(ring[3:])
        centre = ring[:3] + R_ring[:, 2] * catalogue.RING_WIDTH / 2
        assert np.linalg.norm(centre - ee[:3]) < 0.002, seed
        site_z = world.data.site_xmat[world.ee_site].reshape(3, 3)[:, 2]
        assert site_z[2] < -np.cos(np.deg2rad(5.0)), seed  # pointing down
        assert R_ring[2, 2] > np.cos(np.deg2rad(5.0)), seed  # lying flat in the hand
        # closed on the ring's 60 mm outside, not on nothing; above the table
        assert abs(world.gripper_width() - 2 * catalogue.RING_OUTER_RADIUS) < 0.002
        assert ring[2] > 0.05 and robot.mode == "hold"
