from __future__ import annotations

import numpy as np
import pytest

from services.robot.arm import Robot
from services.sim.driver import MuJoCoDriver
from services.sim.world import World


@pytest.fixture()
def sim() -> tuple[World, MuJoCoDriver, Robot]:
    """A fresh world with the two grasp-and-place objects, arm at home, holding."""
    world = World(
        ("cracker_box", "master_chef_can"),
        poses={"cracker_box": [0.55, -0.2, 0.0, 0, 0, 0, 1], "master_chef_can": [0.55, 0.2, 0.0, 0, 0, 0, 1]},
    )
    driver = MuJoCoDriver(world)
    robot = Robot(driver)
    return world, driver, robot


def ee_speed(driver: MuJoCoDriver) -> float:
    return float(np.linalg.norm(driver.state().ee_twist[:3]))
