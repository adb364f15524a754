"""Randomised scene layouts of the simulated world (simulation only): what the robot's
``robot/sim_layout`` verb runs in its control thread (:mod:`services.robot.service`).

Placements go beyond what the demonstrations saw: the teacher's scenes use x 0.42–0.68 m,
y ±0.30 m for the box tasks and the measurement unit at x 0.48–0.60, |y| 0.08–0.22, facing the
centre line ±14°; these use the whole reachable placement area and every yaw for the objects,
and x 0.45–0.64, |y| 0.04–0.26, ±20° for the unit.

The layouts live in the robot package because the robot node serves them and must not depend
on the demo; ``services/demo/scenes.py`` (the demo's in-process evaluation) holds the same
functions until it re-exports these.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

EVAL_X = (0.38, 0.72)
EVAL_Y = (-0.35, 0.35)
EVAL_UNIT_X = (0.45, 0.64)
EVAL_UNIT_Y = (0.04, 0.26)  # distance from the centre line; the unit stands on either side
EVAL_UNIT_YAW = (-0.35, 0.35)  # rad about facing the centre line (±20°; the teacher ±14°)

LAYOUTS: dict[str, tuple[str, ...]] = {
    "box_cans": ("cracker_box", "master_chef_can", "potted_meat_can"),
    "box_can": ("cracker_box", "master_chef_can"),
    "ring_in_gripper": ("ring_measurement_unit", "bearing_ring"),
    "ring": ("ring_measurement_unit", "bearing_ring"),
}


class LayoutError(ValueError):
    """A layout that this world cannot show (an object missing, an unknown layout)."""


def random_unit_pose(rng: np.random.Generator, world: Any | None = None) -> FloatArray:
    """A measurement-unit pose beyond the teacher's: its plate faces the robot's centre line from
    either side (as the teacher places it), with wider position and yaw ranges; with ``world``,
    only poses where the arm can hold the ring in front of the unit are drawn."""
    from services.robot.world import TABLE_Z

    reach: Any = None
    if world is not None:
        try:
            from services.robot.driver import MuJoCoDriver
            from services.robot.teacher import ring_start_configuration

            driver = MuJoCoDriver(world)

            def reach(u: FloatArray) -> bool:
                return ring_start_configuration(driver, u, world.q()) is not None
        except ImportError:
            reach = None
    unit = np.zeros(7)
    for _ in range(60):
        side = float(rng.choice([-1.0, 1.0]))
        yaw = side * np.pi / 2 + float(rng.uniform(*EVAL_UNIT_YAW))
        x, y = rng.uniform(*EVAL_UNIT_X), side * rng.uniform(*EVAL_UNIT_Y)
        unit = np.r_[x, y, TABLE_Z, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
        if reach is None or reach(unit):
            return unit
    raise LayoutError("no reachable pose for the measurement unit in the evaluation range")


def lay_out(world: Any, robot: Any | None, layout: str, rng: np.random.Generator) -> dict[str, FloatArray]:
    """Put the arm home and lay out ``layout`` at random; returns the true object poses.

    ``robot`` (a :class:`services.robot.arm.Robot`) is set to hold where the arm now is; for
    ``ring_in_gripper`` it is needed to close the gripper on the ring.
    """
    if layout not in LAYOUTS:
        raise LayoutError(f"unknown layout {layout!r}; known: {', '.join(LAYOUTS)}")
    missing = [n for n in LAYOUTS[layout] if n not in world.object_names]
    if missing:
        raise LayoutError(f"layout {layout!r} needs {missing}, which this world does not hold")
    world.reset_arm()
    if robot is not None:
        robot.set_mode("hold")
    if layout == "ring_in_gripper":
        from services.robot.teacher import place_ring_in_gripper

        if robot is None:
            raise LayoutError("the ring_in_gripper layout needs the robot (to close the gripper)")
        unit = random_unit_pose(rng, world)
        world.park([n for n in world.object_names if n != "ring_measurement_unit"])
        world.place({"ring_measurement_unit": unit})
        place_ring_in_gripper(world, robot, unit)
        return world.object_poses()
    if layout == "ring":
        # the unit as for insert_ring, the ring lying flat on the table in front of the robot
        unit = random_unit_pose(rng, world)
        poses = world.random_scene(
            rng, ["bearing_ring"], fixed={"ring_measurement_unit": unit}, x_range=EVAL_X, y_range=EVAL_Y
        )
        poses["ring_measurement_unit"] = world.object_pose("ring_measurement_unit")
        if robot is not None:
            robot.set_mode("hold")
        return dict(poses)
    poses = world.random_scene(rng, list(LAYOUTS[layout]), x_range=EVAL_X, y_range=EVAL_Y)
    if robot is not None:
        robot.set_mode("hold")
    return dict(poses)
