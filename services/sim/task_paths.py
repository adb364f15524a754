"""The simulated teacher's paths: the path vocabulary and the geometry behind it.

A task file (``tasks/*.yaml``, :mod:`shared.tasks`) lists its teacher's path as waypoints in the
path vocabulary (docs/tasks.md), which :func:`plan_generic` turns into
:class:`~services.sim.hand.Waypoint` s relative to the objects' poses at the start, the hand's
start pose or earlier waypoints. The three thesis tasks' paths, measured against the arm's reach
and the objects' physics, were code planners until the vocabulary could say them; their files
now give the same waypoints (tests/sim/test_task_paths_data.py keeps the planners as the
reference). The rest is geometry the scene samplers and layouts share with the paths: the side
grip (:func:`side_quat`, :func:`ring_grip_pose`), the just-picked ring (:func:`ring_pick_pose`),
the face a side grasp takes and where it is reachable (:func:`pour_approach_direction`,
:func:`pour_reachable`).

The path varies between demonstrations the way people do (:class:`Variation`, seeded): overall
speed ×0.8–1.25, per-segment timing ±10 %, approach height +5–9 cm, a sideways bulge of up to
4 cm on transport segments, grasp height ±5 mm, place offset ±8 mm, grasp yaw ±2°, a turn of
12–35° either way while carrying an object, a tilt of 100–120° (past the vertical, as one
empties a box); which waypoint takes which, and how much, is the task file's ``vary``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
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


#: Where the side grasp and pour is feasible for this arm (measured: ``check_trajectory`` on the
#: side grasp's path, ``tasks/grasp_and_pour.yaml``, slowed down, from home, with the 3° joint
#: margin): the more the hand has to point forwards (``θ`` from the ±y axis), the further out
#: the box must stand, else joint 4 (the elbow) folds to its limit; also a little further out
#: beyond |y| 0.13 m.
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


def _turn_about_z(q: ArrayLike, angle: float) -> FloatArray:
    if angle == 0.0:
        return np.asarray(q, float).copy()
    return (Rotation.from_rotvec([0.0, 0.0, angle]) * Rotation.from_quat(q)).as_quat()


def down_quat(yaw: float) -> FloatArray:
    """Gripper pointing down with the fingers closing along world ``(cos yaw, sin yaw)``, the yaw
    as given (:func:`top_down_quat` of a top grasp folds it to [0, π) for the wrist's sake; a hand
    holding something carries on at the yaw it has)."""
    x = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return Rotation.from_matrix(np.stack([x, np.cross(z, x), z], axis=1)).as_quat()


def _turned(yaw: float, v: ArrayLike) -> FloatArray:
    """``v`` turned by ``yaw`` about the vertical (z kept)."""
    out = np.asarray(v, float).copy()
    c, s = np.cos(yaw), np.sin(yaw)
    out[:2] = [c * out[0] - s * out[1], s * out[0] + c * out[1]]
    return out


def _factor(f: float | Sequence[float]) -> FloatArray:
    """A variation's factor as a 3-vector: a number moves up, a 3-vector along the offset's axes."""
    return np.array([0.0, 0.0, float(f)]) if isinstance(f, int | float) else np.asarray(f, float)


def _scalar(vary: Mapping[str, float | Sequence[float]], key: str) -> float:
    """A variation's factor that is a number (the registry refuses a vector for all but the heights)."""
    f = vary.get(key, 0.0)
    if not isinstance(f, int | float):
        raise ValueError(f"vary.{key}: a number, got {list(f)}")
    return float(f)


def plan_generic(
    steps: Sequence[WaypointSpec], scene: Mapping[str, FloatArray], start: FloatArray, v: Variation
) -> list[Waypoint]:
    """Waypoints from the generic path vocabulary (docs/tasks.md), relative to the objects'
    poses at the start (``scene``), to the hand's start pose (``at: start``) or to an earlier
    waypoint (``at: NAME``).

    Position: the object's frame origin (its bottom centre), its ``top`` or a point of it
    (fractions of its size, or m in its frame), turned by its yaw; the height from a height
    expression where one is given (``z``: the table, an object or a waypoint, plus catalogue
    heights, plus the depth of an earlier grasp); plus ``offset`` (world axes, or the object's
    yaw-turned axes with ``axes: object``); plus the variations the step takes (``vary``:
    ``approach_height`` and ``grasp_height`` raise it, or move it along a 3-vector of factors,
    ``place_offset`` shifts it sideways). Orientation: ``top_down`` (fingers across the object: its
    yaw folded to [0, π), as the built-in top grasp), ``down`` (not folded), ``side`` (horizontal,
    pointing along ``approach_deg`` from the object's x axis), ``keep`` (the previous waypoint's),
    ``start`` or ``same`` (the pose ``at`` names); the yaw is ``yaw_of``'s (default ``at``), its
    pose's or its task frame's (``frame: task``); ``yaw_deg`` and the ``yaw``/``carry_turn``
    variations turn it about the vertical, ``tilt`` about an axis of ``yaw_of``. ``bulge`` (its
    sign picks the side) bows the segment towards the waypoint sideways.
    """
    start = np.asarray(start, float)
    named: dict[str, tuple[FloatArray, str]] = {}  # waypoint name -> (its pose, its ``at``)

    def pose_of(name: str) -> FloatArray:
        if name == "start":
            return start
        if name in named:
            return named[name][0]
        return np.asarray(scene[name], float)

    out: list[Waypoint] = []
    prev = start.copy()
    for step in steps:
        f = step.vary

        def yaw(name: str, frame: str = step.frame) -> float:
            if frame == "task" and name in scene and name not in named:
                return _yaw_of(catalogue.task_frame(name, scene[name]))
            return _yaw_of(pose_of(name))

        anchor = pose_of(step.at)
        base, yaw_at = anchor[:3].copy(), yaw(step.at)
        if step.reference != "origin":
            size = np.asarray(catalogue.get(step.at).size, float)
            if step.reference == "top":
                base[2] += size[2]
            else:
                ref = step.reference
                local = size * np.asarray(ref.size, float) if ref.size is not None else np.asarray(ref.point)
                base += _turned(yaw_at, local)
        if step.z is not None:
            h = step.z
            if h.from_ is not None:
                base[2] = TABLE_Z if h.from_ == "table" else pose_of(h.from_)[2]
            for n, k in h.heights.items():
                base[2] += k * catalogue.get(n).size[2]
            if h.grip is not None:
                grip_pose, grip_at = named[h.grip]
                base[2] += grip_pose[2] - pose_of(grip_at)[2]
        off = np.asarray(step.offset, float) + (
            _factor(f.get("approach_height", 0.0)) * v.approach_height
            + _factor(f.get("grasp_height", 0.0)) * v.grasp_height
        )
        if step.axes == "object":
            off = _turned(yaw_at, off)
        off[:2] += _scalar(f, "place_offset") * np.asarray(v.place_offset)
        turn = np.deg2rad(step.yaw_deg) + _scalar(f, "yaw") * v.yaw
        carry = _scalar(f, "carry_turn") * v.carry_turn
        yaw_of = step.yaw_of or step.at
        if step.orientation == "top_down":
            q = top_down_quat(grasp_yaw(yaw(yaw_of) + turn) + carry)
        elif step.orientation == "down":
            q = down_quat(yaw(yaw_of) + turn + carry)
        elif step.orientation == "side":
            q = side_quat(yaw(yaw_of) + np.deg2rad(step.approach_deg) + turn + carry)
        else:
            source = {"keep": prev, "start": start, "same": anchor}[step.orientation]
            q = _turn_about_z(source[3:], turn + carry)
        if step.tilt is not None:
            axis = _turned(yaw(yaw_of), step.tilt.axis)
            angle = np.deg2rad(step.tilt.deg) + _scalar(f, "tilt") * v.tilt
            q = (Rotation.from_rotvec(axis * angle) * Rotation.from_quat(q)).as_quat()
        pose = _pose(base + off, q)
        b = _scalar(f, "bulge")
        bulge = _bulge(prev, pose, v.bulge * abs(b), float(np.sign(b)) * v.bulge_dir) if b else np.zeros(3)
        gripper = {"close": 0.0, "open": 1.0}.get(step.gripper) if step.gripper else None
        out.append(
            Waypoint(pose, step.duration, gripper=gripper, settle=step.settle, dwell=step.dwell, bulge=bulge)
        )
        if step.name is not None:
            named[step.name] = (pose, step.at)
        prev = pose
    return out
