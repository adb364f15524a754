"""Scenes of the simulated teacher: samplers, the ring in the gripper, measurements.

The built-in scene samplers a task file names (``scene: {sampler: ...}``, ranges from the file),
how a held object gets into the gripper before a demonstration (``held_start: ring_pick``) and
the built-in measurements behind ``fact`` predicates (``measure: [ring_contacts]``): physics-only
evidence the judge (:mod:`shared.judge`, no simulator) gets as numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from services.robot.arm import Robot
from services.sim.driver import MuJoCoDriver
from services.sim.task_paths import (
    RING_START_LOCAL,
    pour_approach_direction,
    pour_reachable,
    ring_grip_pose,
    ring_pick_pose,
)
from services.sim.world import RING_SEAT, TABLE_Z, World, home_pose
from shared import objects as catalogue
from shared.geometry import quat_to_matrix
from shared.tasks import TaskSpec

FloatArray = NDArray[np.float64]


_RING_SEEDS = [
    np.array([s1 * a, 0.8, 0.0, -1.5, s5 * b, -1.1, 0.0])
    for a in (0.0, 0.5)
    for b in (0.0, 1.0)
    for s1 in (1.0, -1.0)
    for s5 in (1.0, -1.0)
]
#: Where an insert-ring demonstration starts: the ring just picked up, lying flat in the hand
#: (gripper pointing down), in front of the unit's plate. Ranges in the unit frame about
#: :data:`RING_SEAT` (x towards the plate, y along it); z is the end-effector's height above the
#: table. The evaluation draws from :data:`RING_PICK_EVAL`, wider.
RING_PICK_TEACH = {"x": (-0.24, -0.16), "y": (-0.08, 0.08), "z": (0.10, 0.16), "yaw": (-1.05, 1.05)}
RING_PICK_EVAL = {"x": (-0.28, -0.12), "y": (-0.12, 0.12), "z": (0.09, 0.19), "yaw": (-1.3, 1.3)}


#: rad a start configuration keeps from every joint limit (the safety check's 3° and room to move)
START_JOINT_MARGIN = float(np.deg2rad(10.0))


def grip_configuration(
    driver: MuJoCoDriver, ee: ArrayLike, q_now: ArrayLike, margin: float = START_JOINT_MARGIN
) -> FloatArray | None:
    """A joint configuration ``margin`` inside the limits with the end-effector at ``ee``;
    None: unreachable so (a start at 2° from joint 4's limit passes the IK and fails the
    safety check, which keeps 3°)."""
    from services.robot.kinematics import solve_ik

    jl = driver.joint_limits
    q0 = np.asarray(q_now, float)
    turned = [q0 + np.r_[np.zeros(6), a] for a in (-np.pi / 2, np.pi / 2, -np.pi / 4, np.pi / 4)]
    best: FloatArray | None = None
    for seed in [q0, *turned, *_RING_SEEDS]:
        res = solve_ik(driver, np.asarray(ee, float), seed, iterations=300, respect_limits=True)
        if res.converged and np.all(res.q > jl[:, 0] + margin) and np.all(res.q < jl[:, 1] - margin):
            # the solution nearest where the arm is: from the same branch of the wrist (a
            # flipped wrist, joint 6 < 0 from home, reached joint 5's or 2's limit later on)
            if best is None or np.linalg.norm(res.q - q0) < np.linalg.norm(best - q0):
                best = res.q
    return best


def ring_start_configuration(
    driver: MuJoCoDriver, unit_pose: ArrayLike, q_now: ArrayLike
) -> FloatArray | None:
    """Joint configuration holding the ring in the side grip in front of the unit (None: unreachable)."""
    return grip_configuration(driver, ring_grip_pose(unit_pose, RING_START_LOCAL), q_now)


def draw_ring_pick(
    driver: MuJoCoDriver,
    unit_pose: ArrayLike,
    q_now: ArrayLike,
    rng: np.random.Generator,
    ranges: Mapping[str, tuple[float, float]] = RING_PICK_TEACH,
    tries: int = 30,
) -> FloatArray:
    """A reachable just-picked pose (:func:`ring_pick_pose`) drawn from ``ranges``."""
    for _ in range(tries):
        ee = ring_pick_pose(
            unit_pose,
            (rng.uniform(*ranges["x"]), rng.uniform(*ranges["y"])),
            float(rng.uniform(*ranges["z"])),
            float(rng.uniform(*ranges.get("yaw", (0.0, 0.0)))),
        )
        if grip_configuration(driver, ee, q_now) is not None:
            return ee
    raise RuntimeError("no reachable pose to hold the picked ring at in front of this unit")


def place_ring_in_gripper(
    world: World, robot: Robot, unit_pose: ArrayLike, grip: ArrayLike | None = None
) -> None:
    """Put the ring in the closed gripper, at rest, the hand at ``grip`` (an end-effector pose;
    default: the side grip in front of the unit, :data:`RING_START_LOCAL`).

    The ring is held across its diameter with its axis along the gripper's approach axis and its
    centre at the end-effector site, as insert-ring holds it (and as a top grasp 10 mm below the
    top of a ring lying flat picks it, the grasp's 10 mm depth in ``tasks/grasp_and_place.yaml``).
    """
    ee = np.asarray(grip, float) if grip is not None else ring_grip_pose(unit_pose, RING_START_LOCAL)
    q_start = grip_configuration(robot.driver, ee, world.q())  # type: ignore[arg-type]
    if q_start is None:
        raise RuntimeError("the pose holding the ring is not reachable")
    world.reset_arm(q_start, gripper_open=True)
    R_ee = quat_to_matrix(ee[3:])
    # the ring's axis (its frame's z) along the approach axis, pointing back towards the palm
    # when the gripper points down (a ring picked up lying flat stays z-up), else forwards
    a = R_ee[:, 2]
    z = -a if a[2] < -0.5 else a
    x = R_ee[:, 0] - (R_ee[:, 0] @ z) * z
    x /= np.linalg.norm(x)
    ring_R = np.stack([x, np.cross(z, x), z], axis=1)
    w = catalogue.RING_WIDTH
    ring_origin = ee[:3] - z * (w / 2)  # ring frame origin is its bottom face centre
    world.place({"bearing_ring": np.r_[ring_origin, Rotation.from_matrix(ring_R).as_quat()]})
    # fingers just clear of the ring so they clamp it before it can fall
    f = catalogue.RING_OUTER_RADIUS + 0.001
    world.data.qpos[world.finger_qpos] = [f, -f]
    mujoco.mj_forward(world.model, world.data)
    robot.set_mode("hold")
    robot.impedance.posture = q_start.copy()
    robot._hold.position = ee[:3].copy()
    robot._hold.rotation = R_ee
    robot.set_gripper(0.0)
    robot.run_for(0.6)


def home_start(world: World) -> FloatArray:
    world.reset_arm()
    return home_pose()


#: m: a rim this close to a contact pin counts as touching it (the second contact of a ring the
#: spring presses against the first; MuJoCo reports contacts only at penetration)
TOUCH_TOLERANCE = 0.0004


def ring_contact_gaps(world: World, unit_pose: ArrayLike) -> dict[str, float]:
    """Gaps (m) between the ring's rim and each contact pin, and how far the ring sits over them."""
    from services.sim.world import CONTACT_ANGLES
    from shared.geometry import relative_pose

    ring = relative_pose(unit_pose, world.object_pose("bearing_ring"))
    R = quat_to_matrix(ring[3:])
    centre = ring[:3] + R[:, 2] * (catalogue.RING_WIDTH / 2)
    out = {}
    for tag, ang in zip(("a", "b"), CONTACT_ANGLES, strict=True):
        c = RING_SEAT[1:] + (catalogue.RING_OUTER_RADIUS + 0.004) * np.array([np.cos(ang), np.sin(ang)])
        out[tag] = float(np.linalg.norm(centre[1:] - c) - (catalogue.RING_OUTER_RADIUS + 0.004))
    # contacts span unit x 0.010..0.040; the ring's back face is at centre x + width/2
    out["depth"] = float(min(centre[0] + catalogue.RING_WIDTH / 2, 0.040) - 0.010)
    return out


def _corridor_clear(box: FloatArray, can: FloatArray) -> bool:
    """Whether the can stays out of the hand's way to the box's narrow side and over the can."""
    ay = pour_approach_direction(box)
    perp = np.array([-ay[1], ay[0]])
    sy = catalogue.get("cracker_box").size[1]
    r_can = 0.5 * catalogue.get("master_chef_can").size[0]
    d = can[:2] - box[:2]
    along, across = float(d @ ay), float(d @ perp)
    in_corridor = -(sy / 2 + 0.30) < along < 0.0 and abs(across) < 0.13 + r_can
    return not in_corridor


def ring_contact_facts(world: World, spec: TaskSpec, scene: Mapping[str, FloatArray]) -> dict[str, float]:
    """``ring_contacts``: the ring rim's gaps to the two contact pins and its depth over them (m)."""
    gaps = ring_contact_gaps(world, scene[spec.frames[0]])
    return {
        "contact_gap_a": gaps["a"],
        "contact_gap_b": gaps["b"],
        "min_contact_gap": min(gaps["a"], gaps["b"]),
        "max_contact_gap": max(gaps["a"], gaps["b"]),
        "contact_depth": gaps["depth"],
    }


#: built-in measurements (shared.tasks.BUILTIN_MEASUREMENTS): facts for ``fact`` predicates
MEASUREMENTS: dict[str, Callable[[World, TaskSpec, Mapping[str, FloatArray]], dict[str, float]]] = {
    "ring_contacts": ring_contact_facts,
}


def _need(world: World, spec: TaskSpec) -> list[str]:
    names = [n for n in spec.task_objects if n in world.object_names]
    if len(names) != len(spec.task_objects):
        raise ValueError(f"task {spec.name!r} needs {spec.task_objects} in the world")
    return names


def sample_uniform(
    world: World, spec: TaskSpec, rng: np.random.Generator, demo_index: int | None
) -> dict[str, FloatArray]:
    """``uniform``: the task's table objects anywhere in ``scene.x`` × ``scene.y``, every yaw."""
    names = [n for n in _need(world, spec) if n != spec.objects.held]
    return world.random_scene(rng, names, x_range=spec.scene.x, y_range=spec.scene.y)


def sample_side_grasp_pour(
    world: World, spec: TaskSpec, rng: np.random.Generator, demo_index: int | None
) -> dict[str, FloatArray]:
    """``side_grasp_pour``: as a person sets up a side grasp: the box (first frame) turned roughly
    sideways, a free corridor for the hand, the container (second frame) beyond it.

    ``demo_index`` (the how-manieth demonstration of a series) lets the teacher show the task on
    both sides of the robot in turn (even: +y, odd: −y), as a person teaching a skill meant for
    both sides would; without it the side is drawn at random. Why it matters: the container's
    task frame has no yaw (an upright cylinder), so the box's place relative to the can and the
    hand's yaw over it differ in sign between the two sides; demonstrations from one side only
    make that frame confident of the wrong sign for the other (measured: 4 demonstrations on +y,
    grasp predicted 0.3 m below the table for boxes on −y).
    """
    names = _need(world, spec)
    box_name, can_name = spec.frames[0], spec.frames[1]
    p: dict[str, Any] = spec.scene.params
    for _ in range(int(p["tries"])):
        side = float(rng.choice([-1.0, 1.0]))
        if demo_index is not None:
            side = 1.0 if demo_index % 2 == 0 else -1.0
        # turned so that the task frame's −y (the face the teacher always grasps) points
        # away from the centre line: yaw −side·(3°…23°), clear of the canonical yaw's cut at 0
        yaw = -side * float(rng.uniform(*p["box_yaw"]))
        box = np.r_[
            rng.uniform(*p["box_x"]),
            side * rng.uniform(*p["box_abs_y"]),
            TABLE_Z + 0.001,
            0,
            0,
            np.sin(yaw / 2),
            np.cos(yaw / 2),
        ]
        if not pour_reachable(box):  # the elbow would fold to its limit
            continue
        # the can beyond the box, away from the centre line the forearm sweeps through
        lo, hi = p["container_abs_y"]
        can_y = (lo, hi) if side > 0 else (-hi, -lo)
        poses = world.random_scene(
            rng, names, fixed={box_name: box}, settle_s=0.0, x_range=tuple(p["container_x"]), y_range=can_y
        )
        if _corridor_clear(poses[box_name], poses[can_name]):
            world.settle(0.3)
            return {n: world.object_pose(n) for n in names}
    raise RuntimeError(f"no scene with a free approach corridor for {spec.name}")


def sample_ring_unit(
    world: World, spec: TaskSpec, rng: np.random.Generator, demo_index: int | None
) -> dict[str, FloatArray]:
    """``ring_unit``: the unit (the frame) with its plate facing the robot's centre line from
    either side, where the arm can hold the ring sideways in front of it; the rest parked."""
    _need(world, spec)
    unit_name = spec.frames[0]
    p: dict[str, Any] = spec.scene.params
    driver = MuJoCoDriver(world)
    for _ in range(int(p["tries"])):  # a pose the arm can reach holding the ring sideways
        side = float(rng.choice([-1.0, 1.0]))
        yaw = side * np.pi / 2 + float(rng.uniform(*p["yaw_jitter"]))
        xy = (rng.uniform(*p["x"]), side * rng.uniform(*p["abs_y"]))
        unit = np.r_[xy, TABLE_Z, 0, 0, np.sin(yaw / 2), np.cos(yaw / 2)]
        if ring_start_configuration(driver, unit, world.q()) is not None:
            break
    else:
        raise RuntimeError("no reachable pose for the measurement unit")
    world.park([n for n in world.object_names if n not in spec.task_objects])
    world.place({unit_name: unit})
    return {unit_name: unit}


Sampler = Callable[[World, TaskSpec, np.random.Generator, "int | None"], dict[str, FloatArray]]
#: built-in scene samplers (shared.tasks.BUILTIN_SAMPLERS)
SAMPLERS: dict[str, Sampler] = {
    "uniform": sample_uniform,
    "side_grasp_pour": sample_side_grasp_pour,
    "ring_unit": sample_ring_unit,
}


def start_ring_pick(
    world: World,
    driver: MuJoCoDriver,
    robot: Robot,
    spec: TaskSpec,
    scene: Mapping[str, FloatArray],
    rng: np.random.Generator,
) -> None:
    """``ring_pick``: the ring held flat as just picked up in front of the unit (``held_params``)."""
    unit = scene[spec.frames[0]]
    ranges = {k: tuple(v) for k, v in spec.scene.held_params.items()} or RING_PICK_TEACH
    pick = draw_ring_pick(driver, unit, world.q(), rng, ranges)
    place_ring_in_gripper(world, robot, unit, pick)


#: built-in starts of a held object (shared.tasks.BUILTIN_HELD_STARTS)
HELD_STARTS: dict[
    str, Callable[[World, MuJoCoDriver, Robot, TaskSpec, Mapping[str, FloatArray], np.random.Generator], None]
] = {"ring_pick": start_ring_pick}
