"""The layouts the robot node serves (``services/robot/layouts.py``; the evaluation re-exports them)."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot.arm import Robot
from services.robot.driver import MuJoCoDriver
from services.robot.layouts import LayoutError, lay_out
from services.robot.world import World


def _fresh() -> tuple[World, Robot]:
    world = World(("cracker_box", "master_chef_can", "potted_meat_can"))
    return world, Robot(MuJoCoDriver(world))


def test_unknown_or_impossible_layouts_are_refused() -> None:
    world, robot = _fresh()
    with pytest.raises(LayoutError, match="unknown layout"):
        lay_out(world, robot, "pyramid", np.random.default_rng(0))
    with pytest.raises(LayoutError, match="needs"):
        lay_out(world, robot, "ring", np.random.default_rng(0))  # no ring in this world
