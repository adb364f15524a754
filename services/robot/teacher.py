"""A simulated teacher: a hand that guides the floating arm through a task, as a person would.

Kinesthetic teaching in simulation: the robot is in zero-gravity mode and the teacher pushes the
end-effector with a wrench (``xfrc_applied`` through :meth:`MuJoCoDriver.apply_hand_wrench`),
a PD "hand" (1000 N/m, 141 Ns/m, 30 Nm/rad, 6 Nms/rad, |F| ≤ 40 N, design/FIELD-NOTES.md)
following a path the teacher has in mind. The recorded motion is the arm's physics response
to that push, never written into the state. The teacher also presses the gripper button:
before closing or opening it waits until the hand has settled (< 3 mm, < 2°).

The path is planned from the object poses at the start (:func:`plan_task`) as waypoints joined
by minimum-jerk segments, and varies between demonstrations the way people do (seeded): overall
speed ×0.8–1.25, per-segment timing ±10 %, approach height +0–4 cm, a sideways bulge of up to
4 cm on transport segments, grasp height ±5 mm, place offset ±8 mm, grasp yaw ±2°, a turn of
12–35° either way while carrying a box to place it, pour tilt 100–120° (past the vertical, as
one empties a box).

Tasks (:data:`TASKS`):

- ``grasp_and_place`` — top grasp of ``cracker_box``, set it on ``master_chef_can``.
- ``grasp_and_pour`` — side grasp of ``cracker_box`` (fingers on its cover and back), carry it
  over ``master_chef_can``, tilt to pour, tilt back, set it down where it was.
- ``insert_ring`` — ``bearing_ring`` already in the gripper, held flat as just picked up in front
  of the unit: hold it there (9 s), carry it flat over the approach pose, turn it into the side
  grip on the way down to it, press the spring-loaded pin down, slip under the two contacts,
  rise onto them, release.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from services.robot.arm import RecordedDemonstration, Robot
from services.robot.control import orientation_error
from services.robot.driver import MuJoCoDriver
from services.robot.trajectory import min_jerk
from services.robot.world import RING_SEAT, TABLE_Z, World, grasp_yaw, home_pose, top_down_quat
from shared import objects as catalogue
from shared.geometry import quat_angle, quat_to_matrix

FloatArray = NDArray[np.float64]

TASKS = ("grasp_and_place", "grasp_and_pour", "insert_ring")
TASK_OBJECTS: dict[str, tuple[str, ...]] = {
    "grasp_and_place": ("cracker_box", "master_chef_can"),
    "grasp_and_pour": ("cracker_box", "master_chef_can"),
    "insert_ring": ("bearing_ring", "ring_measurement_unit"),
}


@dataclass
class HandGains:
    stiffness: float = 1000.0  # N/m
    damping: float = 141.0  # Ns/m
    rot_stiffness: float = 30.0  # Nm/rad
    rot_damping: float = 6.0  # Nms/rad
    max_force: float = 40.0  # N
    max_torque: float = 6.0  # Nm
    integral: float = 3000.0  # N/(m·s): a person adapts to a carried weight within a second or so
    max_integral_force: float = 10.0  # N


@dataclass
class Waypoint:
    """Where the hand goes next, how long it takes, and what it does on arrival."""

    pose: FloatArray
    duration: float
    gripper: float | None = None  # press the gripper button on arrival (0 close, 1 open)
    settle: bool = False  # wait until settled before the gripper action
    dwell: float = 0.0  # s to wait after arriving (and after the gripper action)
    bulge: FloatArray = field(default_factory=lambda: np.zeros(3))  # m, peak sideways offset


@dataclass
class TeachOutcome:
    duration: float  # s simulated
    tracking_rms: float  # m between the hand's reference and the end-effector
    peak_force: float  # N
    completed: bool  # every waypoint reached in time
    unsettled: list[str] = field(default_factory=list)  # where the hand could not settle, and how far off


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
#: grasp of another skill take the first half of a combination (thesis 5.4, design TPKMP.md).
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


PLANNERS: dict[str, Callable[[Mapping[str, FloatArray], FloatArray, Variation], list[Waypoint]]] = {
    "grasp_and_place": plan_grasp_and_place,
    "grasp_and_pour": plan_grasp_and_pour,
    "insert_ring": plan_insert_ring,
}


def plan_task(
    task: str, scene: Mapping[str, FloatArray], start: ArrayLike, variation: Variation
) -> list[Waypoint]:
    if task not in PLANNERS:
        raise ValueError(f"unknown teaching task {task!r}; known: {', '.join(TASKS)}")
    held = {"insert_ring": "bearing_ring"}.get(task)  # already in the gripper, not on the table
    missing = [n for n in TASK_OBJECTS[task] if n not in scene and n != held]
    if missing:
        raise ValueError(f"task {task!r} needs {missing} in the scene, which holds {sorted(scene)}")
    return PLANNERS[task](scene, np.asarray(start, float), variation)


class SimulatedTeacher:
    """Pushes the end-effector of a zero-gravity :class:`Robot` along planned waypoints."""

    def __init__(self, robot: Robot, driver: MuJoCoDriver, gains: HandGains | None = None) -> None:
        self.robot = robot
        self.driver = driver
        self.gains = gains or HandGains()
        self._integral = np.zeros(3)

    def _push(
        self, p_ref: FloatArray, v_ref: FloatArray, R_ref: FloatArray, w_ref: FloatArray
    ) -> tuple[float, float]:
        s = self.robot.driver.state()
        g = self.gains
        e = p_ref - s.ee_pose[:3]
        self._integral = np.clip(
            self._integral + e * self.driver.dt,
            -g.max_integral_force / g.integral,
            g.max_integral_force / g.integral,
        )
        F = g.stiffness * e + g.damping * (v_ref - s.ee_twist[:3]) + g.integral * self._integral
        nf = float(np.linalg.norm(F))
        if nf > g.max_force:
            F *= g.max_force / nf
        er = orientation_error(R_ref, s.ee_rot)
        T = g.rot_stiffness * er + g.rot_damping * (w_ref - s.ee_twist[3:])
        nt = float(np.linalg.norm(T))
        if nt > g.max_torque:
            T *= g.max_torque / nt
        self.driver.apply_hand_wrench(F, T)
        return float(np.linalg.norm(p_ref - s.ee_pose[:3])), min(nf, g.max_force)

    def guide(
        self,
        waypoints: list[Waypoint],
        speed: float = 1.0,
        timing: tuple[float, ...] = (),
        settle_timeout: float = 3.0,
    ) -> TeachOutcome:
        """Guide the arm through ``waypoints``; the robot must be in zero-gravity mode.

        The hand lets go (its wrench is cleared) however this ends, also when the robot refuses a
        command midway (e-stop).
        """
        if self.robot.mode != "zero_gravity":
            raise RuntimeError(f"the teacher needs zero-gravity mode, the robot is in {self.robot.mode!r}")
        try:
            return self._guide(waypoints, speed, timing, settle_timeout)
        finally:
            self.driver.clear_hand_wrench()

    def _guide(
        self, waypoints: list[Waypoint], speed: float, timing: tuple[float, ...], settle_timeout: float
    ) -> TeachOutcome:
        dt = self.driver.dt
        t_start = self.driver.time
        self._integral = np.zeros(3)
        errors: list[float] = []
        peak = 0.0
        completed = True
        unsettled: list[str] = []
        current = self.robot.driver.state().ee_pose.copy()
        for k, wp in enumerate(waypoints):
            scale = (timing[k] if k < len(timing) else 1.0) / speed
            T = max(wp.duration * scale, 0.3)
            # a person's wrist and arm have top speeds: ≤ 1.2 rad/s and ≤ 0.4 m/s at the peak
            turn = float(quat_angle(current[3:], wp.pose[3:]))
            T = max(T, 1.875 * turn / 1.2, 1.875 * float(np.linalg.norm(wp.pose[:3] - current[:3])) / 0.4)
            r0 = Rotation.from_quat(current[3:])
            rel = (r0.inv() * Rotation.from_quat(wp.pose[3:])).as_rotvec()
            R0 = r0.as_matrix()
            angle = float(np.linalg.norm(rel))
            axis = rel / angle if angle > 1e-12 else np.array([0.0, 0.0, 1.0])
            Kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            Kx2 = Kx @ Kx
            w_dir = R0 @ rel  # world-frame angular velocity direction × angle
            n = int(round(T / dt))
            for i in range(1, n + 1):
                s = i / n
                b = min_jerk(s)
                bd = 30 * s**2 * (1 - s) ** 2 / T  # d/dt of the minimum-jerk blend
                hump, hump_d = np.sin(np.pi * s), np.pi * np.cos(np.pi * s) / T
                p_ref = current[:3] + b * (wp.pose[:3] - current[:3]) + hump * wp.bulge
                v_ref = bd * (wp.pose[:3] - current[:3]) + hump_d * wp.bulge
                th = b * angle
                R_ref = R0 @ (np.eye(3) + np.sin(th) * Kx + (1.0 - np.cos(th)) * Kx2)
                w_ref = w_dir * bd
                e, f = self._push(p_ref, v_ref, R_ref, w_ref)
                errors.append(e)
                peak = max(peak, f)
                self.robot.step()
            target_R = quat_to_matrix(wp.pose[3:])
            if wp.settle:
                waited = 0.0
                while waited < settle_timeout:
                    e, f = self._push(wp.pose[:3], np.zeros(3), target_R, np.zeros(3))
                    self.robot.step()
                    waited += dt
                    st = self.robot.driver.state()
                    ang = np.linalg.norm(orientation_error(target_R, st.ee_rot))
                    if e < 0.003 and ang < np.deg2rad(2.0) and np.linalg.norm(st.ee_twist[:3]) < 0.01:
                        break
                else:
                    completed = False
                    unsettled.append(
                        f"waypoint {k}: {e * 1000:.1f} mm, {np.degrees(ang):.1f}°, "
                        f"{np.linalg.norm(st.ee_twist[:3]) * 1000:.0f} mm/s after {settle_timeout:.0f} s"
                    )
            if wp.gripper is not None:
                self.robot.set_gripper(wp.gripper)
            for _ in range(int(round(wp.dwell / dt))):
                self._push(wp.pose[:3], np.zeros(3), target_R, np.zeros(3))
                self.robot.step()
            current = wp.pose.copy()
        self.driver.clear_hand_wrench()
        err = np.asarray(errors) if errors else np.zeros(1)
        return TeachOutcome(
            self.driver.time - t_start, float(np.sqrt(np.mean(err**2))), peak, completed, unsettled
        )


RING_START_LOCAL = RING_SEAT + np.array([-0.10, 0.0, 0.05])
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
    top of a ring lying flat picks it, :data:`TOP_GRASP_DEPTH`).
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


@dataclass
class DemoRun:
    """A simulated demonstration and whether the task really happened in the physics."""

    demo: RecordedDemonstration
    outcome: TeachOutcome
    success: bool
    detail: str
    scene: dict[str, FloatArray]
    variation: Variation


def task_success(
    world: World, task: str, scene: Mapping[str, FloatArray], max_lift: float, max_tilt: float = 0.0
) -> tuple[bool, str]:
    """Judge a demonstration by the true object poses afterwards (the physics is the referee)."""
    if task in ("grasp_and_place", "grasp_and_pour"):
        box = world.object_pose("cracker_box")
        can = world.object_pose("master_chef_can")
        tilt = float(np.degrees(np.arccos(np.clip(quat_to_matrix(box[3:])[2, 2], -1.0, 1.0))))
        lifted = max_lift - scene["cracker_box"][2]
        if task == "grasp_and_place":
            dz = box[2] - (can[2] + catalogue.get("master_chef_can").size[2])
            dxy = float(np.hypot(*(box[:2] - can[:2])))
            ok = lifted > 0.05 and abs(dz) < 0.01 and dxy < 0.03 and tilt < 10.0
            return (
                ok,
                f"lifted {lifted * 1000:.0f} mm, on the can: dz {dz * 1000:.1f} mm, "
                f"dxy {dxy * 1000:.1f} mm, tilt {tilt:.1f}°",
            )
        moved = float(np.linalg.norm(box[:2] - scene["cracker_box"][:2]))
        can_moved = float(np.linalg.norm(can[:2] - scene["master_chef_can"][:2]))
        ok = (
            lifted > 0.05
            and max_tilt > 60.0
            and tilt < 10.0
            and box[2] > TABLE_Z - 0.005
            and can_moved < 0.02
        )
        return ok, (
            f"lifted {lifted * 1000:.0f} mm, poured at {max_tilt:.0f}°, set back {moved * 1000:.0f} mm away "
            f"upright (tilt {tilt:.1f}°), can moved {can_moved * 1000:.0f} mm"
        )
    if task == "insert_ring":
        # the three-point measurement: the ring rests on the pin (a physics contact) and its rim is
        # within TOUCH_TOLERANCE of both contact pins, over their length (not hanging off the front)
        pin = world.contacts_between("bearing_ring", "ring_measurement_unit/pin_tip") > 0
        gaps = ring_contact_gaps(world, scene["ring_measurement_unit"])
        depth = gaps["depth"]
        pressed_up = min(gaps["a"], gaps["b"]) <= 0.0  # the spring holds it against a contact
        ok = pin and pressed_up and max(gaps["a"], gaps["b"]) < TOUCH_TOLERANCE and depth > 0.005
        return ok, (
            f"ring on the pin: {pin}, gap to contact a {gaps['a'] * 1000:.2f} mm, "
            f"b {gaps['b'] * 1000:.2f} mm, {depth * 1000:.0f} mm over the contacts"
        )
    raise ValueError(f"unknown teaching task {task!r}")


#: m: a rim this close to a contact pin counts as touching it (the second contact of a ring the
#: spring presses against the first; MuJoCo reports contacts only at penetration)
TOUCH_TOLERANCE = 0.0004


def ring_contact_gaps(world: World, unit_pose: ArrayLike) -> dict[str, float]:
    """Gaps (m) between the ring's rim and each contact pin, and how far the ring sits over them."""
    from services.robot.world import CONTACT_ANGLES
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


def random_task_scene(
    world: World, task: str, rng: np.random.Generator, demo_index: int | None = None
) -> dict[str, FloatArray]:
    """A random scene for ``task`` (arm at home); for insert_ring also puts the ring in the gripper.

    ``demo_index`` (the how-manieth demonstration of a series) lets a grasp-and-pour teacher show
    the task on both sides of the robot in turn (even: +y, odd: −y), as a person teaching a
    skill meant for both sides would; without it the side is drawn at random. Why it matters:
    the container's task frame has no yaw (an upright cylinder), so the box's place relative to
    the can and the hand's yaw over it differ in sign between the two sides; demonstrations from
    one side only make that frame confident of the wrong sign for the other, and the fused
    prediction leaves both frames' means (measured: 4 demonstrations on +y, grasp predicted 0.3 m
    below the table for boxes on −y).
    """
    world.reset_arm()
    if task == "insert_ring":
        # the plate faces the robot's centre line: the ring is pushed sideways, away from it
        driver = MuJoCoDriver(world)
        for _ in range(30):  # a pose the arm can reach holding the ring sideways
            side = float(rng.choice([-1.0, 1.0]))
            yaw = side * np.pi / 2 + float(rng.uniform(-0.25, 0.25))
            xy = (rng.uniform(0.48, 0.6), side * rng.uniform(0.08, 0.22))
            unit = np.r_[xy, TABLE_Z, 0, 0, np.sin(yaw / 2), np.cos(yaw / 2)]
            if ring_start_configuration(driver, unit, world.q()) is not None:
                break
        else:
            raise RuntimeError("no reachable pose for the measurement unit")
        others = [n for n in world.object_names if n not in ("bearing_ring", "ring_measurement_unit")]
        world.park(others)
        world.place({"ring_measurement_unit": unit})
        return {"ring_measurement_unit": unit}
    names = [n for n in TASK_OBJECTS[task] if n in world.object_names]
    if len(names) != len(TASK_OBJECTS[task]):
        raise ValueError(f"task {task!r} needs {TASK_OBJECTS[task]} in the world")
    if task == "grasp_and_pour":
        # as a person sets up a side grasp: box turned roughly sideways, a free corridor for the hand
        for _ in range(100):
            side = float(rng.choice([-1.0, 1.0]))
            if demo_index is not None:
                side = 1.0 if demo_index % 2 == 0 else -1.0
            # turned so that the task frame's −y (the face the teacher always grasps) points
            # away from the centre line: yaw −side·(3°…23°), clear of the canonical yaw's cut at 0
            yaw = -side * float(rng.uniform(0.06, 0.40))
            box = np.r_[
                rng.uniform(0.45, 0.62),
                side * rng.uniform(0.06, 0.16),
                TABLE_Z + 0.001,
                0,
                0,
                np.sin(yaw / 2),
                np.cos(yaw / 2),
            ]
            if not pour_reachable(box):  # the elbow would fold to its limit
                continue
            # the can beyond the box, away from the centre line the forearm sweeps through
            can_y = (0.22, 0.36) if side > 0 else (-0.36, -0.22)
            poses = world.random_scene(
                rng, names, fixed={"cracker_box": box}, settle_s=0.0, x_range=(0.4, 0.68), y_range=can_y
            )
            if _corridor_clear(poses["cracker_box"], poses["master_chef_can"]):
                world.settle(0.3)
                return {n: world.object_pose(n) for n in names}
        raise RuntimeError("no scene with a free approach corridor for grasp_and_pour")
    return world.random_scene(rng, names, x_range=(0.42, 0.68), y_range=(-0.3, 0.3))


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


def run_simulated_demonstration(
    world: World,
    driver: MuJoCoDriver,
    robot: Robot,
    task: str,
    rng: np.random.Generator,
    scene: Mapping[str, FloatArray] | None = None,
    scene_ground_truth: bool = True,
    on_cycle: Callable[[Robot], None] | None = None,
) -> DemoRun:
    """Lay out a scene (unless given), teach one demonstration of ``task`` and judge it."""
    if task not in TASKS:
        raise ValueError(f"unknown teaching task {task!r}; known: {', '.join(TASKS)}")
    if scene is None:
        scene = random_task_scene(world, task, rng)
    scene = {k: np.asarray(v, float) for k, v in scene.items()}
    if task == "insert_ring":
        unit = scene["ring_measurement_unit"]
        pick = draw_ring_pick(driver, unit, world.q(), rng)
        place_ring_in_gripper(world, robot, unit, pick)
    variation = Variation.draw(rng)
    plan = plan_task(task, scene, driver.state().ee_pose, variation)
    watched = TASK_OBJECTS[task][0]
    max_lift = [world.object_pose(watched)[2]]
    max_tilt = [0.0]
    body = world.model.body(watched).id

    def cycle(r: Robot) -> None:
        max_lift[0] = max(max_lift[0], float(world.data.xpos[body][2]))
        max_tilt[0] = max(max_tilt[0], float(np.degrees(np.arccos(np.clip(world.data.xmat[body][8], -1, 1)))))
        if on_cycle is not None:
            on_cycle(r)

    previous = robot.on_cycle
    robot.on_cycle = cycle
    try:
        robot.start_demonstration(
            task,
            scene,
            scene_ground_truth,
            metadata={"teacher": "simulated", "variation": variation.__dict__},
        )
        outcome = teacher_for(robot, driver).guide(plan, variation.speed, variation.timing)
        demo = robot.stop_demonstration()
        assert demo is not None
        robot.run_for(0.5)
    finally:
        robot.on_cycle = previous
    ok, detail = task_success(world, task, scene, max_lift[0], max_tilt[0])
    demo.metadata.update(
        {
            "success": ok,
            "detail": detail,
            "tracking_rms": outcome.tracking_rms,
            "peak_force": outcome.peak_force,
        }
    )
    return DemoRun(demo, outcome, ok, detail, dict(scene), variation)


def teacher_for(robot: Robot, driver: MuJoCoDriver) -> SimulatedTeacher:
    return SimulatedTeacher(robot, driver)
