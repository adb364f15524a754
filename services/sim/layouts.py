"""New randomised scenes for evaluation and the demo's conversation (simulation only).

Placements go beyond what the demonstrations saw, inside what the arm can reach for the task:

- box tasks, grasp-and-place (teacher: x 0.42–0.68 m, y ±0.30 m, every yaw): objects anywhere
  in the **measured reachable area** :data:`PLACE_REACH_R` — 0.43–0.70 m from the robot's base
  axis, |y| ≤ 0.40 m — with every yaw. Measured (``check_trajectory`` on the teacher's
  grasp-and-place path, slowed down, every 30° of yaw): a box farther than 0.73 m or a can
  farther than 0.71 m from the base axis is out of reach at carry height (IK finds no
  configuration); a box nearer than 0.41 m drives joint 4 to its limit. The demonstrated
  rectangle's far corners (0.68, ±0.30: 0.74 m) lie outside it; the area sampled here reaches
  beyond the rectangle towards the base (x down to 0.32 m at |y| 0.30) and sideways (|y| 0.40).
- grasp-and-pour (teacher: box x 0.45–0.62, |y| 0.06–0.16, yaw 3°–23° turned so that the face
  it grasps looks towards the centre line; the can beyond the box at |y| 0.22–0.36):
  :func:`pour_scene` — box x 0.42–0.68, |y| 0.03–0.22, yaw 2°–40°, where the measured
  feasibility of the side grasp allows (``services.sim.task_paths.pour_reachable``: the more
  the hand must point forwards, the further out the box; joint 4 folds to its limit
  otherwise), the can 0.12–0.28 m beyond the box and ±0.10 m along x (within the reachable
  area), the meat can anywhere off the hand's path.
- the measurement unit: x 0.45–0.64, |y| 0.04–0.26, ±20° about facing the centre line (the
  teacher x 0.48–0.60, |y| 0.08–0.22, ±14°); for ``ring_in_gripper`` the ring held flat as just
  picked up in front of it (``services.sim.scenes.RING_PICK_EVAL``, wider than taught).
- the ring holder (``ring``): x 0.40–0.64, |y| ≤ 0.30 inside the reachable area, any yaw, its
  axis at least 10 cm beyond the unit's footprint circle; the ring lies flat on it, any yaw, up
  to 2 mm off its axis.

:func:`lay_out` is what the robot's ``sim_layout`` verb runs in its control thread; the in-process
evaluation (``services/demo``) uses the same functions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: the ring holder (the ``ring`` layout): where the combined skill picks the ring from
HOLDER_X = (0.40, 0.64)
HOLDER_Y = (-0.30, 0.30)
HOLDER_GAP = 0.10  # m at least between the holder's axis and the unit's footprint circle
PLACE_X = (0.30, 0.70)  # the bounding box of the reachable area below
PLACE_Y = (-0.40, 0.40)
#: m from the base axis (z) where the box tasks' objects are reachable (measured, see above)
PLACE_REACH_R = (0.43, 0.70)
#: grasp-and-pour: box position and yaw (rad, turned by −side·yaw), the can beyond it
POUR_BOX_X = (0.42, 0.68)
POUR_BOX_Y = (0.03, 0.22)  # distance from the centre line
POUR_BOX_YAW = (0.03, 0.70)
POUR_CAN_BEYOND = (0.12, 0.28)  # m further from the centre line than the box
POUR_CAN_DX = (-0.10, 0.10)
EVAL_UNIT_X = (0.45, 0.64)
EVAL_UNIT_Y = (0.04, 0.26)  # distance from the centre line; the unit stands on either side
EVAL_UNIT_YAW = (-0.35, 0.35)  # rad about facing the centre line (±20°; the teacher ±14°)

LAYOUTS: dict[str, tuple[str, ...]] = {
    "box_cans": ("cracker_box", "master_chef_can", "potted_meat_can"),
    "box_can": ("cracker_box", "master_chef_can"),
    "pour": ("cracker_box", "master_chef_can"),
    "ring_in_gripper": ("ring_measurement_unit", "bearing_ring"),
    "ring": ("ring_measurement_unit", "bearing_ring", "ring_holder"),
}


class LayoutError(ValueError):
    """A layout that this world cannot show (an object missing, an unknown layout)."""


def random_unit_pose(rng: np.random.Generator, world: Any | None = None) -> FloatArray:
    """A measurement-unit pose beyond the teacher's: its plate faces the robot's centre line from
    either side (as the teacher places it), with wider position and yaw ranges; with ``world``,
    only poses where the arm can hold the ring in front of the unit are drawn."""
    from services.sim.world import TABLE_Z

    reach: Any = None
    if world is not None:
        from services.sim.driver import MuJoCoDriver
        from services.sim.scenes import ring_start_configuration

        driver = MuJoCoDriver(world)

        def reach(u: FloatArray) -> bool:
            return ring_start_configuration(driver, u, world.q()) is not None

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
    if layout == "pour":
        return pour_scene(world, rng)
    if layout == "ring_in_gripper":
        from services.sim.driver import MuJoCoDriver
        from services.sim.scenes import RING_PICK_EVAL, draw_ring_pick, place_ring_in_gripper

        if robot is None:
            raise LayoutError("the ring_in_gripper layout needs the robot (to close the gripper)")
        unit = random_unit_pose(rng, world)
        world.park([n for n in world.object_names if n != "ring_measurement_unit"])
        world.place({"ring_measurement_unit": unit})
        # the ring held flat as just picked up, somewhere in front of the unit (wider than taught)
        pick = draw_ring_pick(MuJoCoDriver(world), unit, world.q(), rng, RING_PICK_EVAL)
        place_ring_in_gripper(world, robot, unit, pick)
        return world.object_poses()
    if layout == "ring":
        # the unit as for insert_ring, the ring lying flat on its holder somewhere else in reach
        unit = random_unit_pose(rng, world)
        world.park([n for n in world.object_names if n not in ("ring_measurement_unit", "ring_holder")])
        world.place({"ring_measurement_unit": unit, "ring_holder": ring_holder_pose(rng, unit)})
        world.place({"bearing_ring": ring_on_holder(world.object_pose("ring_holder"), rng)})
        world.settle(0.3)
        if robot is not None:
            robot.set_mode("hold")
        return world.object_poses()
    poses = reachable_scene(world, rng, list(LAYOUTS[layout]))
    if robot is not None:
        robot.set_mode("hold")
    return dict(poses)


def scatter(
    world: Any, robot: Any | None, names: list[str], rng: np.random.Generator
) -> dict[str, FloatArray]:
    """Put the arm home and ``names`` upright at random in the reachable area (every yaw), the rest
    of the world parked: a table a person rearranged between demonstrations of a new task."""
    missing = [n for n in names if n not in world.object_names]
    if missing:
        raise LayoutError(f"no {missing} in this world")
    world.reset_arm()
    if robot is not None:
        robot.set_mode("hold")
    poses = reachable_scene(world, rng, names)
    if robot is not None:
        robot.set_mode("hold")
    return dict(poses)


def ring_holder_pose(rng: np.random.Generator, unit: FloatArray) -> FloatArray:
    """A ring-holder pose in the holder range and inside the reachable area of the top grasp
    (:data:`PLACE_REACH_R`; nearer the base joint 4 folds to its limit), clear of the unit."""
    from services.sim.world import TABLE_Z
    from shared import objects as catalogue

    sx, sy, _ = catalogue.get("ring_measurement_unit").size
    unit_r = 0.5 * float(np.hypot(sx, sy))
    for _ in range(500):
        xy = np.array([rng.uniform(*HOLDER_X), rng.uniform(*HOLDER_Y)])
        if np.hypot(*(xy - unit[:2])) >= unit_r + HOLDER_GAP and in_reach(np.r_[xy, 0.0]):
            yaw = float(rng.uniform(-np.pi, np.pi))
            return np.r_[xy, TABLE_Z, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
    raise LayoutError("no place for the ring holder clear of the measurement unit")


def ring_on_holder(holder: FloatArray, rng: np.random.Generator, slack: float = 0.002) -> FloatArray:
    """The bearing ring lying flat on the holder's post: any yaw, up to ``slack`` off its axis
    (as a person drops it on), resting on the post's top."""
    from shared import objects as catalogue

    yaw = float(rng.uniform(-np.pi, np.pi))
    off = rng.uniform(-slack, slack, 2)
    return np.r_[
        holder[0] + off[0],
        holder[1] + off[1],
        holder[2] + catalogue.HOLDER_HEIGHT + 0.0005,
        0.0,
        0.0,
        np.sin(yaw / 2),
        np.cos(yaw / 2),
    ]


def in_reach(pose: FloatArray) -> bool:
    """Whether an object standing at ``pose`` is inside the box tasks' reachable area."""
    r = float(np.hypot(pose[0], pose[1]))
    return PLACE_REACH_R[0] <= r <= PLACE_REACH_R[1] and PLACE_Y[0] <= pose[1] <= PLACE_Y[1]


def reachable_scene(world: Any, rng: np.random.Generator, names: list[str]) -> dict[str, FloatArray]:
    """Upright, non-overlapping objects at random in the reachable area, every yaw; settled."""
    for _ in range(200):
        poses = world.random_scene(rng, names, x_range=PLACE_X, y_range=PLACE_Y, settle_s=0.0)
        if all(in_reach(p) for p in poses.values()):
            world.settle(0.3)
            return {n: world.object_pose(n) for n in poses}
    raise LayoutError(f"no layout of {names} inside the reachable area {PLACE_REACH_R} m")


def pour_scene(world: Any, rng: np.random.Generator) -> dict[str, FloatArray]:
    """A novel grasp-and-pour scene (ranges in the module docstring): the box turned so that the
    face the skill grasps (its task frame's −y side) looks roughly towards the centre line, the
    can beyond it, the hand's corridor to the box and over the can free of the other objects."""
    from services.sim.scenes import _corridor_clear
    from services.sim.task_paths import pour_reachable
    from services.sim.world import TABLE_Z

    names = [n for n in ("cracker_box", "master_chef_can", "potted_meat_can") if n in world.object_names]
    if names[:2] != ["cracker_box", "master_chef_can"]:
        raise LayoutError("the pour scene needs the cracker box and the master chef can")

    def upright(x: float, y: float, yaw: float) -> FloatArray:
        return np.array([x, y, TABLE_Z + 0.001, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])

    for _ in range(500):
        side = float(rng.choice([-1.0, 1.0]))
        bx, by = rng.uniform(*POUR_BOX_X), side * rng.uniform(*POUR_BOX_Y)
        box = upright(bx, by, -side * rng.uniform(*POUR_BOX_YAW))
        can = upright(bx + rng.uniform(*POUR_CAN_DX), by + side * rng.uniform(*POUR_CAN_BEYOND), 0.0)
        if not (pour_reachable(box) and in_reach(box) and in_reach(can) and _corridor_clear(box, can)):
            continue
        if (
            np.hypot(*(box[:2] - can[:2]))
            < world.footprint_radius("cracker_box") + world.footprint_radius("master_chef_can") + 0.02
        ):
            continue
        fixed = {"cracker_box": box, "master_chef_can": can}
        rest = names[2:]
        poses = world.random_scene(rng, rest, fixed=fixed, x_range=PLACE_X, y_range=PLACE_Y, settle_s=0.0)
        if all(in_reach(poses[n]) and _corridor_clear(box, poses[n]) for n in rest):
            world.settle(0.3)
            return {n: world.object_pose(n) for n in poses}
    raise LayoutError("no grasp-and-pour layout with a free corridor inside the reachable area")
