"""The layouts the robot node serves (``services/robot/layouts.py``) are the evaluation's.

``services/demo/scenes.py`` (the in-process evaluation) holds the same functions until it
re-exports the robot's; this guards against the two drifting apart: for the same seed both
must put every object at the same pose.
"""

from __future__ import annotations

import numpy as np
import pytest

from services.robot.arm import Robot
from services.robot.driver import MuJoCoDriver
from services.robot.layouts import LAYOUTS, LayoutError, in_reach, lay_out
from services.robot.world import World


def _fresh() -> tuple[World, Robot]:
    world = World(("cracker_box", "master_chef_can", "potted_meat_can"))
    return world, Robot(MuJoCoDriver(world))


def test_robot_layouts_match_the_evaluation_scenes() -> None:
    from services.demo import scenes

    for seed in (3, 4):
        w1, r1 = _fresh()
        w2, r2 = _fresh()
        a = lay_out(w1, r1, "box_cans", np.random.default_rng(seed))
        b = scenes.lay_out(w2, r2, "box_cans", np.random.default_rng(seed))
        assert set(a) == set(b) == set(LAYOUTS["box_cans"])
        for name in a:
            assert np.abs(a[name] - b[name]).max() < 1e-9, name
            assert in_reach(a[name])


def test_unknown_or_impossible_layouts_are_refused() -> None:
    world, robot = _fresh()
    with pytest.raises(LayoutError, match="unknown layout"):
        lay_out(world, robot, "pyramid", np.random.default_rng(0))
    with pytest.raises(LayoutError, match="needs"):
        lay_out(world, robot, "ring", np.random.default_rng(0))  # no ring in this world
