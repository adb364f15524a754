"""The simulated teacher's paths: built-in measured planners and the generic path vocabulary.

A task file (``tasks/*.yaml``, :mod:`shared.tasks`) either names a built-in planner here
(``path: {planner: grasp_and_place}``: the three thesis tasks, whose paths were measured against
the arm's reach and the objects' physics) or lists waypoints in the generic vocabulary, which
:func:`plan_generic` turns into :class:`~services.sim.hand.Waypoint` s relative to the objects'
poses at the start (docs/tasks.md).

The path varies between demonstrations the way people do (:class:`Variation`, seeded): overall
speed ×0.8–1.25, per-segment timing ±10 %, approach height +0–4 cm, a sideways bulge of up to
4 cm on transport segments, grasp height ±5 mm, place offset ±8 mm, grasp yaw ±2°, a turn of
12–35° either way while carrying a box to place it, pour tilt 100–120° (past the vertical, as
one empties a box).

- ``grasp_and_place`` — top grasp of ``cracker_box``, set it on ``master_chef_can``.
- ``grasp_and_pour`` — side grasp of ``cracker_box`` (fingers on its cover and back), carry it
  over ``master_chef_can``, tilt to pour, tilt back, set it down where it was.
- ``insert_ring`` — ``bearing_ring`` already in the gripper, held flat as just picked up in front
  of the unit: hold it there (9 s), carry it flat over the approach pose, turn it into the side
  grip on the way down to it, press the spring-loaded pin down, slip under the two contacts,
  rise onto them, release.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from services.sim.hand import Waypoint
from services.sim.world import RING_SEAT, TABLE_Z, grasp_yaw, top_down_quat
from shared import objects as catalogue
from shared.geometry import quat_to_matrix
from shared.tasks import WaypointSpec

FloatArray = NDArray[np.float64]


@dataclass
class Variation:
    """Human-like differences between demonstrations (drawn by :meth:`draw`)."""

    speed: float = 1.0
    timing: tuple[float, ...] = ()
    approach_height: float = 0.06
    bulge: float = 0.0
    bulge_dir: float = 0.0
    grasp_height: float = 0.0
    place_offset: tuple[float, float] = (0.0, 0.0)
    yaw: float = 0.0
    tilt: float = np.deg2rad(90.0)
    carry_turn: float = 0.0

    @classmethod
    def draw(cls, rng: np.random.Generator) -> Variation:
        return cls(
            speed=float(rng.uniform(0.8, 1.25)),
            timing=tuple(rng.uniform(0.9, 1.1, 16).tolist()),
            approach_height=float(rng.uniform(0.05, 0.09)),
            bulge=float(rng.uniform(0.0, 0.04)),
            bulge_dir=float(rng.choice([-1.0, 1.0])),
            grasp_height=float(rng.uniform(-0.005, 0.005)),
            place_offset=(float(rng.uniform(-0.008, 0.008)), float(rng.uniform(-0.008, 0.008))),
            yaw=float(np.deg2rad(rng.uniform(-2.0, 2.0))),
            tilt=float(np.deg2rad(rng.uniform(100, 120))),
            carry_turn=float(np.deg2rad(rng.uniform(12.0, 35.0)) * rng.choice([-1.0, 1.0])),
        )


def _yaw_of(pose: ArrayLike) -> float:
    R = quat_to_matrix(np.asarray(pose, float)[3:])
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _pose(p: ArrayLike, q: ArrayLike) -> FloatArray:
    return np.r_[np.asarray(p, float), np.asarray(q, float)]


def _bulge(a: ArrayLike, b: ArrayLike, amount: float, sign: float) -> FloatArray:
    d = np.asarray(b, float)[:3] - np.asarray(a, float)[:3]
    side = np.cross([0.0, 0.0, 1.0], d)
    n = np.linalg.norm(side)
    return np.zeros(3) if n < 1e-6 else side / n * amount * sign


#: m below an object's top where the top grasp puts the end-effector site (the pads' centre line).
#: Why 10 mm: the skill carries this depth to every object it is used on (thesis 5.3: the grasp is
#: learned relative to the object's frame), and 10 mm is the middle of the 20 mm bearing ring lying
#: flat — exactly where insert-ring holds it (site at the ring's centre, fingertips 0.8 mm past its
#: face) — so "the grasp of grasp-and-place + insert-ring" holds the ring as insert-ring expects.
#: On the 213 mm cracker box the pads still cover 14 mm of its sides (80 N of friction for 4 N).
TOP_GRASP_DEPTH = 0.010


def plan_grasp_and_place(scene: Mapping[str, FloatArray], start: FloatArray, v: Variation) -> list[Waypoint]:
    box, can = scene["cracker_box"], scene["master_chef_can"]
    H = catalogue.get("cracker_box").size[2]
    can_h = catalogue.get("master_chef_can").size[2]
    yaw = grasp_yaw(_yaw_of(box) + v.yaw)  # fingers across the box's 72 mm side
    q_grasp = top_down_quat(yaw)
    grasp_z = box[2] + H - TOP_GRASP_DEPTH + v.grasp_height  # palm 31 mm above the site clears the top
    above_box = _pose([box[0], box[1], box[2] + H + v.approach_height], q_grasp)
    grasp = _pose([box[0], box[1], grasp_z], q_grasp)
    # the box's bottom 24 mm (+ half the approach variation) over the can's top: the hand carries
    # at the height it did with the 21 mm grasp (11 mm higher, cans at the far edge of the
    # reachable area were out of reach at carry height)
    carry_z = TABLE_Z + can_h + (grasp_z - box[2]) + 0.024 + v.approach_height * 0.5
    lift = _pose([box[0], box[1], carry_z], q_grasp)
    place_xy = can[:2] + np.asarray(v.place_offset)
    # a person carrying the box turns it a little on the way (any yaw sits on a can): the box's
    # frame is sure of the hand while grasping, and of its orientation only then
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


def pour_approach_direction(box: ArrayLike) -> FloatArray:
    """Horizontal unit vector the hand moves along to grasp the box from its narrow side.

    Always the same face relative to the box's **task frame** (``shared.objects.task_frame``,
    yaw canonical in [0, π)): the hand moves along the frame's −y, which points into the half
    plane away from the robot (x ≥ 0), so the gripper reaches forwards or sideways, never back
    towards the base. Of the two equal-looking narrow faces the canonical frame picks one, so
    every demonstration approaches the same way in the frame the skill is learned in (choosing
    by the box's place in the world gave +y in some demonstrations and −y in others, and the
    learned orientation averaged the two).
    """
    frame = catalogue.task_frame("cracker_box", np.asarray(box, float))
    yaw = _yaw_of(frame)
    return np.array([np.sin(yaw), -np.cos(yaw)])


#: Where the side grasp and pour is feasible for this arm (measured: ``check_trajectory`` on
#: :func:`plan_grasp_and_pour`, slowed down, from home, with the 3° joint margin): the more the
#: hand has to point forwards (``θ`` from the ±y axis), the further out the box must stand,
#: else joint 4 (the elbow) folds to its limit; also a little further out beyond |y| 0.13 m.
#: x ≥ 0.44 + 0.24·θ (+0.3·(|y| − 0.13)) was the boundary; :func:`pour_reachable` adds 2 cm.
POUR_REACH = {"x0": 0.46, "per_rad": 0.24, "y_knee": 0.13, "per_m_y": 0.3}


def pour_reachable(box: ArrayLike) -> bool:
    """Whether the side grasp, carry and pour of a box standing at ``box`` is inside the measured
    feasible area (:data:`POUR_REACH`); boxes whose grasped face looks away from the centre line
    (the hand would come from outside) were not measured and count as unreachable."""
    b = np.asarray(box, float)
    ay = pour_approach_direction(b)
    side = 1.0 if b[1] >= 0 else -1.0
    if ay[1] * side < 0:
        return False
    theta = float(np.arcsin(np.clip(abs(ay[0]), 0.0, 1.0)))
    x_min = (
        POUR_REACH["x0"]
        + POUR_REACH["per_rad"] * theta
        + POUR_REACH["per_m_y"] * max(0.0, abs(float(b[1])) - POUR_REACH["y_knee"])
    )
    return bool(b[0] >= x_min)


def side_quat(approach_yaw: float) -> FloatArray:
    """Horizontal gripper (z along ``approach_yaw`` in the table plane), fingers closing horizontally."""
    z = np.array([np.cos(approach_yaw), np.sin(approach_yaw), 0.0])
    y = np.array([0.0, 0.0, -1.0])  # finger-closing axis x must be horizontal: x = y × z
    x = np.cross(y, z)
    return Rotation.from_matrix(np.stack([x, y, z], axis=1)).as_quat()


def plan_grasp_and_pour(scene: Mapping[str, FloatArray], start: FloatArray, v: Variation) -> list[Waypoint]:
    box, can = scene["cracker_box"], scene["master_chef_can"]
    sx, sy, H = catalogue.get("cracker_box").size
    can_h = catalogue.get("master_chef_can").size[2]
    ay = pour_approach_direction(box)
    approach_yaw = float(np.arctan2(ay[1], ay[0])) + v.yaw
    q_side = side_quat(approach_yaw)
    grasp_z = box[2] + 0.62 * H + v.grasp_height
    depth = sy / 2 - 0.025  # site 25 mm in from the box's edge: the palm (31 mm behind) stays clear
    centre = box[:2]
    grasp_xy = centre - ay * depth
    pre_xy = centre - ay * (sy / 2 + 0.07 + v.approach_height * 0.3)
    pre = _pose([pre_xy[0], pre_xy[1], grasp_z], q_side)
    grasp = _pose([grasp_xy[0], grasp_xy[1], grasp_z], q_side)
    lift_z = TABLE_Z + can_h + 0.07 + H * 0.4 + v.approach_height * 0.5
    lift = _pose([grasp_xy[0], grasp_xy[1], lift_z], q_side)
    # over the can: the hand above the can's centre (the same place in the can's frame whatever
    # the box's yaw, so the container frame is consistent across demonstrations), then tilt
    # about the gripper approach axis; the box's centre stays within ~65 mm of the can's axis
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
        Waypoint(down, 1.4, dwell=0.4),  # lowered until the box stands (it may have slipped a little)
        Waypoint(down, 0.3, gripper=1.0, dwell=0.5),
        Waypoint(retreat, 1.2),
    ]


def ring_grip_pose(unit: ArrayLike, ring_centre_local: ArrayLike) -> FloatArray:
    """End-effector pose holding the ring with its centre at a unit-frame point.

    The gripper points horizontally along the unit's +x (towards the measurement plate) and
    pinches the ring across its horizontal diameter, so the palm stays behind the ring, clear of
    the contacts above it and the pin below it.
    """
    u = np.asarray(unit, float)
    R_u = quat_to_matrix(u[3:])
    c = u[:3] + R_u @ np.asarray(ring_centre_local, float)
    yaw_u = float(np.arctan2(R_u[1, 0], R_u[0, 0]))
    return _pose(c, side_quat(yaw_u))


#: s the teacher holds the just-picked ring still before bringing it to the unit (a person takes
#: hold of the arm, then moves). Why it matters: the unit's frame is unsure of the hand for the
#: first half of the motion and sure of it in the second (the insertion), which is what lets the
#: grasp of another skill take the first half of a combination (thesis 5.4; docs/skills.md).
RING_HOLD_S = 9.0


def plan_insert_ring(scene: Mapping[str, FloatArray], start: FloatArray, v: Variation) -> list[Waypoint]:
    """Hold the ring where it was picked, lift it, carry it flat to 10 cm above the approach
    pose, turn it into the side grip on the way down to that pose, then the two-stage
    insertion: press the pin down in front of the contacts, slip under them, rise onto them,
    release, back off."""
    unit = scene["ring_measurement_unit"]
    seat = RING_SEAT
    # stage 1 in front of the contacts, over the pin's front part; then press, slip, rise
    x1 = seat[0] - 0.022
    press_z = seat[2] - 0.012
    lifted = np.asarray(start, float).copy()
    lifted[2] += 0.05 + v.approach_height * 0.3
    far_local = [x1 - 0.07 - v.approach_height * 0.3, 0.0, seat[2] + 0.03 + v.approach_height * 0.2]
    far = ring_grip_pose(unit, far_local)
    # 10 cm above the far pose, still flat in the hand; the turn into the side grip happens on the
    # way down from there to the far pose, in front of the unit (turned while carried from
    # wherever the ring was picked, or in place up there, the wrist met joint 6's limit: 6 of 10
    # and 2 of 10 of the combined skill's executions refused)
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


RING_START_LOCAL = RING_SEAT + np.array([-0.10, 0.0, 0.05])


def ring_pick_pose(unit_pose: ArrayLike, offset: ArrayLike, height: float, yaw: float = 0.0) -> FloatArray:
    """End-effector pose holding the ring flat (gripper pointing down) as just picked up.

    ``offset`` (2,) is the unit-frame (x, y) offset from the seat, ``height`` the end-effector's
    height above the table. With ``yaw`` 0 the fingers close along the same line as in the side
    grip at the unit (:func:`ring_grip_pose`), so turning into that grip is a pure 90° pitch
    about it; ``yaw`` (rad) turns the hand about the vertical from there. A ring is round: a
    person picks it at whatever angle the hand comes, so demonstrations start at many yaws —
    which keeps the unit's frame from being sure of the hand's orientation before the
    insertion, where a combination gives the grasp of another skill the say.
    """
    u = np.asarray(unit_pose, float)
    off = np.asarray(offset, float)
    R_u = quat_to_matrix(u[3:])
    p = u[:3] + R_u @ (RING_SEAT + np.array([off[0], off[1], 0.0]))
    x0 = quat_to_matrix(side_quat(float(np.arctan2(R_u[1, 0], R_u[0, 0]))))[:, 0]
    c, s_ = np.cos(yaw), np.sin(yaw)
    x = np.array([c * x0[0] - s_ * x0[1], s_ * x0[0] + c * x0[1], 0.0])
    z = np.array([0.0, 0.0, -1.0])
    R = np.stack([x, np.cross(z, x), z], axis=1)
    return _pose([p[0], p[1], TABLE_Z + height], Rotation.from_matrix(R).as_quat())


Planner = Callable[[Mapping[str, FloatArray], FloatArray, Variation], list[Waypoint]]
#: the built-in planners a task file may name (``path: {planner: NAME}``; shared.tasks.BUILTIN_PLANNERS)
PLANNERS: dict[str, Planner] = {
    "grasp_and_place": plan_grasp_and_place,
    "grasp_and_pour": plan_grasp_and_pour,
    "insert_ring": plan_insert_ring,
}


def _turn_about_z(q: ArrayLike, angle: float) -> FloatArray:
    if angle == 0.0:
        return np.asarray(q, float).copy()
    return (Rotation.from_rotvec([0.0, 0.0, angle]) * Rotation.from_quat(q)).as_quat()


def plan_generic(
    steps: Sequence[WaypointSpec], scene: Mapping[str, FloatArray], start: FloatArray, v: Variation
) -> list[Waypoint]:
    """Waypoints from the generic path vocabulary (docs/tasks.md), relative to the objects'
    poses at the start (``scene``) or to the hand's start pose (``at: start``).

    Position: the object's frame origin (its bottom centre) or its ``top``, plus ``offset``
    (world axes, or the object's yaw-turned axes with ``axes: object``), plus the variations the
    step takes (``vary``: ``approach_height`` and ``grasp_height`` raise it, ``place_offset``
    shifts it sideways). Orientation: ``top_down`` (fingers across the object: its yaw folded to
    [0, π), as the built-in top grasp), ``side`` (horizontal, pointing along ``approach_deg``
    from the object's x axis), ``keep`` (the previous waypoint's) or ``start``; ``yaw_deg`` and
    the ``yaw``/``carry_turn`` variations turn it about the vertical. ``bulge`` (its sign picks
    the side) bows the segment towards the waypoint sideways.
    """
    start = np.asarray(start, float)
    out: list[Waypoint] = []
    prev = start.copy()
    for step in steps:
        f = step.vary
        if step.at == "start":
            base, yaw_obj = start[:3].copy(), _yaw_of(start)
        else:
            obj = np.asarray(scene[step.at], float)
            base, yaw_obj = obj[:3].copy(), _yaw_of(obj)
            if step.reference == "top":
                base[2] += catalogue.get(step.at).size[2]
        off = np.asarray(step.offset, float).copy()
        if step.axes == "object":
            c, s = np.cos(yaw_obj), np.sin(yaw_obj)
            off[:2] = [c * off[0] - s * off[1], s * off[0] + c * off[1]]
        off[2] += (
            f.get("approach_height", 0.0) * v.approach_height + f.get("grasp_height", 0.0) * v.grasp_height
        )
        off[:2] += f.get("place_offset", 0.0) * np.asarray(v.place_offset)
        turn = np.deg2rad(step.yaw_deg) + f.get("yaw", 0.0) * v.yaw
        carry = f.get("carry_turn", 0.0) * v.carry_turn
        if step.orientation == "top_down":
            q = top_down_quat(grasp_yaw(yaw_obj + turn) + carry)
        elif step.orientation == "side":
            q = side_quat(yaw_obj + np.deg2rad(step.approach_deg) + turn + carry)
        else:
            q = _turn_about_z((prev if step.orientation == "keep" else start)[3:], turn + carry)
        pose = _pose(base + off, q)
        b = f.get("bulge", 0.0)
        bulge = _bulge(prev, pose, v.bulge * abs(b), float(np.sign(b)) * v.bulge_dir) if b else np.zeros(3)
        gripper = {"close": 0.0, "open": 1.0}.get(step.gripper) if step.gripper else None
        out.append(
            Waypoint(pose, step.duration, gripper=gripper, settle=step.settle, dwell=step.dwell, bulge=bulge)
        )
        prev = pose
    return out
