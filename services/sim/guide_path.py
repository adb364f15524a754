"""``skillweave robot guide --path PATH.yaml``: a scripted hand guides the arm over the bus.

For automation and tests, a demonstration of any task without a person and without the built-in
teacher's code: the path is a file in **the task registry's path format** (``path: waypoints:``
of ``tasks/*.yaml``, docs/tasks.md "The path vocabulary") — a whole
task file, or a file with ``task:`` and ``path:`` only. Its waypoints are relative to named
objects' frames and are planned by the registry's own planner (:func:`services.sim.teacher.plan_task`
for a task file; :func:`services.sim.task_paths.plan_generic` for a bare path) from the objects'
poses — perception's
scene (``perception/capture``), or with ``--no-perception`` the simulator's ground truth
(``robot/sim_scene``) — with a person's variation (:class:`~services.sim.task_paths.Variation`,
seeded by ``--seed``: speed, timing, approach height, bulge, grasp height, place offset, yaw).

The hand follows the waypoints the way the simulated teacher's does (minimum-jerk segments, a
person's top speeds 0.4 m/s and 1.2 rad/s, settling before the gripper is pressed), but from
outside the robot: every 20 ms it reads the measured end-effector pose (``robot/state``) and
sends the twist that brings the arm onto the reference (feed-forward plus a proportional pull on
the pose error), and the robot's force-limited PD hand (:mod:`services.robot.guiding`, ≤ 40 N)
pushes the zero-gravity arm at the control rate. Why a twist and not a wrench computed here: a
PD as stiff as a person's hand (1000 N/m) closed over the bus at 50 Hz with its latency would
ring; the stiff part runs in the robot's cycle, the pose loop here. The recording is the arm's
physics response to the push, as with any device; gripper and start/stop are the robot's
``robot/teach`` verbs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError
from scipy.spatial.transform import Rotation

from services.robot.control import orientation_error
from services.robot.guide_client import GuideClient, GuideError
from services.robot.guiding import GuideLimits
from services.robot.trajectory import min_jerk
from shared.bus import Bus, BusError
from shared.geometry import quat_to_matrix
from shared.messages import CaptureRequest, Empty, Scene, SceneReply, SimSceneReply
from shared.tasks import PathSpec, TaskError, TaskSpec, parse_task, read_yaml

if TYPE_CHECKING:
    from services.sim.hand import Waypoint
    from services.sim.task_paths import Variation

FloatArray = NDArray[np.float64]
Planner = Callable[[Mapping[str, FloatArray], FloatArray, "Variation"], "list[Waypoint]"]

#: 1/s: how hard the hand pulls the arm back onto the reference (position and orientation)
POSE_GAIN = 4.0
#: settled before a gripper action: within 3 mm, 2° and 1 cm/s (the simulated teacher's)
SETTLE_M, SETTLE_DEG, SETTLE_SPEED = 0.003, 2.0, 0.01


class PathFileError(ValueError):
    """The path file cannot be used (the message names the file and the field)."""


@dataclass
class GuidePath:
    """A path file: the task it demonstrates and how to plan its waypoints."""

    task: str
    plan: Planner
    objects: tuple[str, ...]  # the objects its waypoints are relative to


def load_path(path: str | Path, task: str | None = None) -> GuidePath:
    """The path of a task file, or of a file with ``task:`` (or ``--task``) and ``path:``."""
    p = Path(path)
    try:
        raw = read_yaml(p)
    except TaskError as exc:
        raise PathFileError(str(exc)) from None
    if not isinstance(raw, dict) or "path" not in raw:
        raise PathFileError(f"{p}: a path file is a mapping with 'path:' (waypoints:), as a task file's")
    # the planners load the simulator (mujoco): only when a path is planned, so a bad file or
    # flag is refused at once
    if "skill" in raw:  # a whole task file: the registry's own parser and planner
        try:
            spec: TaskSpec = parse_task(raw, p)  # the file is read once
        except TaskError as exc:
            raise PathFileError(str(exc)) from None
        if spec.path is None:  # a task a person taught by hand (skillweave teach without --path)
            raise PathFileError(f"{p}: the task file has no path: (its demonstrations were guided by hand)")
        objs = spec.path.anchor_objects or spec.task_objects

        def plan_spec(s: Mapping[str, FloatArray], st: FloatArray, v: Variation) -> list[Waypoint]:
            from services.sim.teacher import plan_task

            return plan_task(spec, s, st, v)

        return GuidePath(task or spec.name, plan_spec, objs)
    extra = sorted(set(raw) - {"path", "task"})
    if extra:
        raise PathFileError(
            f"{p}: unknown key(s) {extra}; a path file has 'task' and 'path' (or is a task file)"
        )
    try:
        ps = PathSpec.model_validate(raw["path"])
    except ValidationError as exc:
        problems = "; ".join(
            f"path.{'.'.join(str(x) for x in e['loc'])}: {e['msg'].removeprefix('Value error, ')}"
            for e in exc.errors()
        )
        raise PathFileError(f"{p}: {problems}") from None
    name = task or raw.get("task")
    if not isinstance(name, str) or not name:
        raise PathFileError(f"{p}: which task does it demonstrate? give 'task:' in the file or --task NAME")
    steps = ps.waypoints

    def plan_path(s: Mapping[str, FloatArray], st: FloatArray, v: Variation) -> list[Waypoint]:
        from services.sim.task_paths import plan_generic

        return plan_generic(steps, s, st, v)

    return GuidePath(name, plan_path, ps.anchor_objects)


def captured_scene(bus: Bus, use_perception: bool) -> tuple[dict[str, FloatArray], Scene | None]:
    """Object poses now and perception's scene to hand the robot at the start (by class), or the
    simulator's ground truth and no scene (the robot then records its own true poses)."""
    if use_perception:
        try:
            reply = bus.get(bus.keys.perception_capture, CaptureRequest(), SceneReply)
        except BusError as exc:
            raise GuideError(
                f"no scene from perception ({exc}); --no-perception plans from the simulator's ground truth"
            ) from None
        objs = reply.scene.objects if reply.scene is not None else []
        return {o.object_class: np.asarray(o.pose, float) for o in objs}, reply.scene
    try:
        sim = bus.get(bus.keys.robot_scene, Empty(), SimSceneReply)
    except BusError as exc:
        raise GuideError(f"no ground truth from the simulator ({exc})") from None
    return {o.name: np.asarray(o.pose, float) for o in sim.objects}, None


@dataclass
class FollowOutcome:
    duration: float  # s of robot time
    tracking_rms: float  # m between the reference and the measured end-effector
    pushes: int
    completed: bool
    unsettled: list[str] = field(default_factory=list)


class PathFollower:
    """Follows waypoints by streaming twists on ``robot/guide`` (see the module docstring)."""

    def __init__(self, client: GuideClient, rate: float = 50.0, limits: GuideLimits | None = None) -> None:
        self.client = client
        self.period = 1.0 / max(20.0, rate)
        self.limits = limits or GuideLimits()
        self._errors: list[float] = []
        self._prev: tuple[float, FloatArray] | None = None
        self.speed = 0.0  # m/s of the end-effector, from the last states
        self._next = time.monotonic()

    def _measure(self) -> tuple[float, FloatArray, FloatArray]:
        s = self.client.state()
        pose = np.asarray(s.ee_pose, float)
        if self._prev is None or s.t_sim - self._prev[0] >= 0.02:
            if self._prev is not None:
                self.speed = float(np.linalg.norm(pose[:3] - self._prev[1][:3]) / (s.t_sim - self._prev[0]))
            self._prev = (s.t_sim, pose)
        return s.t_sim, pose[:3], quat_to_matrix(pose[3:])

    def _send(
        self, p_ref: FloatArray, v_ref: FloatArray, R_ref: FloatArray, w_ref: FloatArray
    ) -> tuple[float, float]:
        """One push towards the reference; returns the position (m) and angle (rad) errors."""
        _t, p, R = self._measure()
        e, er = p_ref - p, orientation_error(R_ref, R)
        self.client.push(twist=np.r_[v_ref + POSE_GAIN * e, w_ref + POSE_GAIN * er])
        now = time.monotonic()
        self._next = max(self._next + self.period, now)  # paced to the rate, never in a burst
        time.sleep(self._next - now)
        return float(np.linalg.norm(e)), float(np.linalg.norm(er))

    def _hold(self, pose: FloatArray, seconds: float, until_settled: bool = False) -> bool:
        R = quat_to_matrix(pose[3:])
        t0 = self.client.state().t_sim
        while True:
            e, ang = self._send(pose[:3], np.zeros(3), R, np.zeros(3))
            t = self.client.state().t_sim
            if until_settled and e < SETTLE_M and np.degrees(ang) < SETTLE_DEG and self.speed < SETTLE_SPEED:
                return True
            if t - t0 >= seconds:
                return not until_settled

    def follow(
        self,
        waypoints: list[Waypoint],
        speed: float = 1.0,
        timing: tuple[float, ...] = (),
        settle_timeout: float = 3.0,
    ) -> FollowOutcome:
        lim = self.limits
        t_start = self.client.state().t_sim
        unsettled: list[str] = []
        current = np.asarray(self.client.state().ee_pose, float)
        pushes0 = self.client.pushes
        for k, wp in enumerate(waypoints):
            # the simulated teacher's segment timing (services.sim.hand.SimulatedTeacher.guide)
            scale = (timing[k] if k < len(timing) else 1.0) / speed
            r0, r1 = Rotation.from_quat(current[3:]), Rotation.from_quat(wp.pose[3:])
            rel = (r0.inv() * r1).as_rotvec()
            angle = float(np.linalg.norm(rel))
            dist = float(np.linalg.norm(wp.pose[:3] - current[:3]))
            T = max(wp.duration * scale, 0.3, 1.875 * angle / lim.max_turn, 1.875 * dist / lim.max_speed)
            R0 = r0.as_matrix()
            w_dir = R0 @ rel
            t0 = self.client.state().t_sim
            while True:
                tau = self.client.state().t_sim - t0
                s = min(tau / T, 1.0)
                b = float(min_jerk(s))
                bd = 30 * s**2 * (1 - s) ** 2 / T
                hump, hump_d = np.sin(np.pi * s), np.pi * np.cos(np.pi * s) / T
                p_ref = current[:3] + b * (wp.pose[:3] - current[:3]) + hump * wp.bulge
                v_ref = bd * (wp.pose[:3] - current[:3]) + hump_d * wp.bulge
                R_ref = R0 @ Rotation.from_rotvec(rel * b).as_matrix()
                e, _ang = self._send(p_ref, v_ref, R_ref, w_dir * bd)
                self._errors.append(e)
                if s >= 1.0:
                    break
            if wp.settle and not self._hold(wp.pose, settle_timeout, until_settled=True):
                _t, p, _R = self._measure()
                unsettled.append(
                    f"waypoint {k}: {np.linalg.norm(wp.pose[:3] - p) * 1000:.1f} mm, "
                    f"{self.speed * 1000:.0f} mm/s after {settle_timeout:.0f} s"
                )
            if wp.gripper is not None:
                self.client.teach("gripper_close" if wp.gripper < 0.5 else "gripper_open")
            if wp.dwell > 0:
                self._hold(wp.pose, wp.dwell)
            current = np.asarray(wp.pose, float).copy()
        err = np.asarray(self._errors) if self._errors else np.zeros(1)
        return FollowOutcome(
            self.client.state().t_sim - t_start,
            float(np.sqrt(np.mean(err**2))),
            self.client.pushes - pushes0,
            not unsettled,
            unsettled,
        )


def run_path(
    bus: Bus,
    path: GuidePath,
    seed: int = 0,
    use_perception: bool = True,
    rate: float = 50.0,
    record: bool = True,
    out: Callable[[str], Any] = print,
) -> int:
    """Plan ``path`` (:func:`load_path`) from the scene and guide one demonstration of it (exit code)."""
    gp = path
    client = GuideClient(bus)
    try:
        bus.wait_alive("robot", timeout=5.0)
        scene, captured = captured_scene(bus, use_perception)
        missing = [n for n in gp.objects if n not in scene]
        if missing:
            raise GuideError(
                f"the path needs {missing} in the scene, which holds {sorted(scene) or 'nothing'}"
            )
        from services.sim.task_paths import Variation

        start = np.asarray(client.state().ee_pose, float)
        variation = Variation.draw(np.random.default_rng(seed))
        try:
            waypoints = gp.plan(scene, start, variation)
        except (KeyError, ValueError) as exc:
            raise GuideError(f"cannot plan the path in this scene: {exc}") from None
        out(f"guide: {len(waypoints)} waypoints of {gp.task} (seed {seed}, speed ×{variation.speed:.2f})")
        if record:
            if captured is not None:  # the scene planned from goes with the start
                client.start(gp.task, captured, "perception")
            else:  # --no-perception: none handed, the robot records its true poses
                client.teach("start", gp.task)
        else:
            client.mode("zero_gravity")
        try:
            outcome = PathFollower(client, rate).follow(waypoints, variation.speed, variation.timing)
        except BaseException:
            if record:
                try:
                    client.teach("cancel")  # a half demonstration is no demonstration
                except GuideError:
                    pass
            raise
        if record:
            client.teach("stop")
        else:
            client.mode("hold")
        out(
            f"guide: {'recorded' if record else 'guided'} {outcome.duration:.1f} s, {outcome.pushes} pushes, "
            f"tracking RMS {outcome.tracking_rms * 1000:.1f} mm"
            + ("" if outcome.completed else f"; not settled: {'; '.join(outcome.unsettled)}")
        )
        return 0 if outcome.completed else 3
    finally:
        client.close()
