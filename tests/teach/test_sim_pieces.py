"""What the simulator adds for teaching new tasks: a bowl things go *into*, and a table laid out
anew with named objects between demonstrations (``robot/sim_layout objects``)."""

from __future__ import annotations

import numpy as np
import pytest

from services.sim.layouts import LayoutError, in_reach, scatter
from services.sim.world import World
from shared.judge import judge, parse_predicate

INSIDE = parse_predicate({"inside": {"object": "potted_meat_can", "container": "bowl"}})


@pytest.fixture(scope="module")
def world() -> World:
    return World(("potted_meat_can", "bowl", "cracker_box"))


@pytest.mark.parametrize(("dx", "yaw"), [(0.0, 0.0), (0.015, 0.8), (-0.02, 2.0)])
def test_a_can_dropped_into_the_bowl_rests_inside_it(world: World, dx: float, yaw: float) -> None:
    bowl = np.array([0.55, 0.0, 0.001, 0, 0, 0, 1.0])
    can = np.array([0.55 + dx, 0.0, 0.03, 0, 0, np.sin(yaw / 2), np.cos(yaw / 2)])
    world.place({"bowl": bowl, "potted_meat_can": can})
    world.settle(1.5)
    final = world.object_poses()
    verdict = judge([INSIDE], final, final)
    assert verdict.ok, verdict.detail
    # it rests in the dish (its bottom below the rim, 55 mm), not on a solid hull's top
    assert final["potted_meat_can"][2] < 0.03
    # and the bowl stays where it was, upright
    assert np.linalg.norm(final["bowl"][:2] - bowl[:2]) < 0.01


def test_a_can_beside_the_bowl_is_not_inside(world: World) -> None:
    world.place(
        {
            "bowl": np.array([0.55, 0.0, 0.001, 0, 0, 0, 1.0]),
            "potted_meat_can": np.array([0.55, 0.2, 0.001, 0, 0, 0, 1.0]),
        }
    )
    world.settle(0.5)
    final = world.object_poses()
    assert not judge([INSIDE], final, final).ok


def test_scatter_lays_out_the_named_objects_in_reach_and_parks_the_rest(world: World) -> None:
    seen = []
    for seed in range(3):
        poses = scatter(world, None, ["potted_meat_can", "bowl"], np.random.default_rng(seed))
        assert set(poses) == {"potted_meat_can", "bowl"}
        assert all(in_reach(p) for p in poses.values())
        assert np.linalg.norm(poses["potted_meat_can"][:2] - poses["bowl"][:2]) > 0.1  # apart
        assert not in_reach(world.object_pose("cracker_box"))  # parked
        seen.append(poses["bowl"][:2])
    assert np.ptp(np.array(seen), axis=0).max() > 0.05  # a new table each time
    with pytest.raises(LayoutError, match="no \\['mug'\\] in this world"):
        scatter(world, None, ["mug"], np.random.default_rng(0))
