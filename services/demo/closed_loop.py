"""The closed loop in one process: the skill's frames followed while the robot executes.

Why: a skill is predicted from the scene at the request; an object pushed while the robot is on
its way would be missed by a motion planned for where it was. Here, every ``period`` seconds of
the robot's time, the frames of the skill's objects are read from a ``track`` function (in the
physics test: the simulator's true poses, *ground-truth tracking*; over the bus it is
perception's tracking), and when one that the robot does not hold moved beyond the threshold
the skill is predicted again from the current phase
(:func:`services.skills.replan.predict_from_phase`), the reference is blended into the new one
within the limits (:func:`services.robot.replan.blend_reference`), checked by the robot's safety
checks from the switch on and swapped in (:meth:`services.robot.arm.Robot.prepare_reference`,
:meth:`~services.robot.arm.Robot.swap_reference`).

Held objects: when the gripper closes, the skill's objects under the hand (within
:data:`GRASP_RADIUS` horizontally) are held; their frames are excluded from then on, for the rest
of the execution.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: m: an object of the skill whose frame origin is this near the hand, horizontally, when the
#: gripper closes is held (a grasp closes over the object; its frame origin may sit at its base)
GRASP_RADIUS = 0.06


@dataclass
class LoopStats:
    """What the loop did: re-plans taken, their latency (frame read → reference swapped), refusals."""

    observations: int = 0
    replans: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    blend_s: list[float] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    held: list[str] = field(default_factory=list)


class ClosedLoop:
    """Follows ``objects``' frames during the robot's running execution (see the module docstring).

    ``pred`` is the prediction the execution was made from, ``frames`` the frames it used,
    ``exec_points`` the number of samples of the executable trajectory sent (the robot may have
    put an approach in front of it), ``track`` returns the objects' current poses by name (a
    missing object is a lost track: the plan stands)."""

    def __init__(
        self,
        robot: Any,
        skill: Any,
        objects: Sequence[str],
        frames: FloatArray,
        pred: Any,
        exec_points: int,
        track: Callable[[], Mapping[str, FloatArray]],
        period: float = 0.1,
    ) -> None:
        from services.robot.replan import phase_along

        self.robot = robot
        self.skill = skill
        self.objects = tuple(objects)
        self.planned = np.asarray(frames, float).copy()
        self.old_poses = np.asarray(pred.poses, float).copy()
        self.s = np.asarray(pred.s, float)
        ref = robot.reference
        if ref is None:
            raise RuntimeError("the closed loop follows a running execution; none runs")
        self.current = ref.traj
        self.phase = phase_along(
            self.current.poses, self.s, self.old_poses, len(self.current.t) - exec_points
        )
        self.track = track
        self.period = float(period)
        self.held: set[int] = set()
        self._next = 0.0
        self._closed = False
        self.stats = LoopStats()

    def _update_held(self, tt: float) -> None:
        """When the gripper command closes, the skill's objects under the hand are held (and stay
        so): decided at the closing only — the closed hand later passes over the place's object."""
        ref = self.robot.reference
        closed = ref is not None and ref.gripper(tt) < 0.5
        if closed and not self._closed:
            ee = self.robot.state.ee_pose[:2]
            d = np.linalg.norm(self.planned[:, :2] - ee, axis=1)
            for i in np.flatnonzero(d < GRASP_RADIUS):
                if int(i) not in self.held:
                    self.held.add(int(i))
                    self.stats.held.append(self.objects[int(i)])
        self._closed = closed

    def tick(self) -> None:
        """Called every control cycle; acts every ``period`` s of the execution's time."""
        tt = self.robot.execution_time
        if tt is None or tt < self._next:
            return
        self._next = tt + self.period
        self._update_held(tt)
        t0 = time.perf_counter()
        poses = self.track()
        self.stats.observations += 1
        if any(o not in poses for o in self.objects):
            return  # a lost track: the plan stands
        from services.skills.scene_frames import frames_from_poses

        observed = frames_from_poses(self.objects, poses, what="the tracked scene")
        self.replan_if_moved(observed, tt, t0)

    def replan_if_moved(self, observed: FloatArray, tt: float, t0: float | None = None) -> bool:
        """Re-predict, blend, check and swap when a frame not held moved; True when swapped."""
        from services.robot.records import ExecutionRejected
        from services.robot.replan import BlendError, blend_reference
        from services.skills.replan import needs_replan, predict_from_phase

        start = time.perf_counter() if t0 is None else t0
        if not needs_replan(self.planned, observed, self.held):
            return False
        k = min(int(np.searchsorted(self.current.t, tt)), len(self.phase) - 1)
        replan = predict_from_phase(self.skill, float(self.phase[k]), self.planned, observed, self.held)
        try:
            blend = blend_reference(
                self.current,
                self.phase,
                tt,
                self.s,
                self.old_poses,
                replan.prediction.poses,
                self.robot.limits,
            )
            sampler = self.robot.prepare_reference(blend.trajectory, tt, window=blend.window)
            self.robot.swap_reference(sampler, tt)
        except (BlendError, ExecutionRejected) as exc:
            self.stats.refused.append(str(getattr(exc, "rejection", exc)))
            self.planned = replan.frames  # not again for the same move
            return False
        self.stats.latencies_ms.append((time.perf_counter() - start) * 1000)
        self.stats.blend_s.append(blend.duration)
        self.stats.replans += 1
        self.planned = replan.frames
        self.old_poses = replan.prediction.poses.copy()
        self.current = blend.trajectory
        return True


# -- the physics test's episode: the can pushed while the box is carried ----------------------
#: m the support is pushed (uniform in this range, any direction on the table)
PUSH_RANGE = (0.03, 0.08)
#: m the carried object must be above where it stood before the push happens (it is carried)
PUSH_AFTER_LIFT = 0.03


@dataclass
class PushedEpisode:
    """One grasp-and-place episode with the support pushed during the carry."""

    index: int
    closed_loop: bool
    success: bool
    detail: str
    push: list[float]  # m: the push's xy displacement ([] when no push was possible)
    stats: LoopStats

    def to_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "closed_loop": self.closed_loop,
            "success": bool(self.success),
            "detail": self.detail,
            "push_mm": [round(1000 * v, 1) for v in self.push],
            "replans": self.stats.replans,
            "latency_ms": [round(v, 2) for v in self.stats.latencies_ms],
            "refused": self.stats.refused,
            "held": self.stats.held,
        }


def _push_target(world: Any, support: str, carried: str, rng: np.random.Generator) -> FloatArray | None:
    """Where ``support`` is pushed to: 3–8 cm in a random direction, clear of every other object
    on the table (footprints + 2 cm) and of the carried object's footprint, on the table's usable
    part (x 0.35..0.75, |y| ≤ 0.38); ``None`` when no direction of 24 tries is clear."""
    pose = world.object_pose(support)
    r = world.footprint_radius(support)
    others = [n for n in world.object_poses() if n not in (support,)]
    for _ in range(24):
        d = rng.uniform(*PUSH_RANGE)
        a = rng.uniform(0.0, 2 * np.pi)
        xy = pose[:2] + d * np.array([np.cos(a), np.sin(a)])
        if not (0.35 <= xy[0] <= 0.75 and abs(xy[1]) <= 0.38):
            continue
        clear = all(
            np.linalg.norm(world.object_pose(n)[:2] - xy) > r + world.footprint_radius(n) + 0.02
            for n in others
            if n != carried
        )
        clear = clear and np.linalg.norm(world.object_pose(carried)[:2] - xy) > r + world.footprint_radius(
            carried
        )
        if clear:
            out = pose.copy()
            out[:2] = xy
            return out
    return None


def run_pushed_episode(
    bench: Any, skill: Any, index: int, seed: int, closed_loop: bool, period: float = 0.1
) -> PushedEpisode:
    """Grasp-and-place on a novel scene; once the box is carried (gripper closed, lifted
    :data:`PUSH_AFTER_LIFT`), the simulator moves the coffee can 3–8 cm in a random direction.
    With ``closed_loop`` the frames are tracked from the simulator's **true poses**
    (ground-truth tracking: no perception in this test) every ``period`` s and the motion is
    re-planned; without, the plan made at the start runs unchanged. Judged by the task's
    ``success.eval`` predicates on the final physics. The same ``(seed, index)`` gives the same
    scene and push in both modes."""
    from services.demo.inproc import random_eval_scene
    from services.robot.arm import ExecutionRejected
    from services.robot.timing import prepare_execution
    from services.sim.teacher import judge_run, run_tracker
    from services.skills.scene_frames import frames_from_poses
    from shared.tasks import get_task

    spec = get_task("grasp_and_place")
    carried, support = spec.frames[0], spec.frames[1]
    rng = np.random.default_rng([seed, 30_000 + index])
    truth = random_eval_scene(bench, "grasp_and_place", rng)
    robot = bench.robot
    robot.set_mode("hold")
    frames = frames_from_poses(spec.frames, truth, what="the scene")
    pred = skill.predict(frames)
    t_exec, p_exec, g_exec = prepare_execution(pred.t, pred.poses, pred.gripper)
    tracker, feed = run_tracker(bench.world, spec.judge_set("eval"), extra=spec.task_objects[:1])
    stats = LoopStats()
    try:
        robot.execute(t_exec, p_exec, g_exec, commander=None)
    except ExecutionRejected as exc:
        return PushedEpisode(index, closed_loop, False, f"rejected: {exc.rejection}", [], stats)
    world = bench.world
    loop = (
        ClosedLoop(robot, skill, spec.frames, frames, pred, len(t_exec), lambda: world.object_poses(), period)
        if closed_loop
        else None
    )
    if loop is not None:
        stats = loop.stats
    push: list[float] = []
    z0 = float(truth[carried][2])
    pushed = False

    def cycle(_r: Any) -> None:
        nonlocal pushed, push
        feed()
        ref, tt = robot.reference, robot.execution_time
        if not pushed and ref is not None and tt is not None and ref.gripper(tt) < 0.5:
            if world.object_pose(carried)[2] > z0 + PUSH_AFTER_LIFT:
                pushed = True
                target = _push_target(world, support, carried, rng)
                if target is not None:
                    push = (target[:2] - world.object_pose(support)[:2]).tolist()
                    world.place({support: target})
        if loop is not None:
            loop.tick()

    robot.on_cycle = cycle
    t_end = bench.driver.time + 90.0
    try:
        while robot.mode == "executing" and bench.driver.time < t_end:
            robot.step()
        robot.run_for(0.5)
    finally:
        robot.on_cycle = None
    res = robot.last_result
    reason = "timeout" if res is None else ("completed" if res.ok else f"aborted: {res.reason}")
    verdict = judge_run(world, spec, truth, tracker, "eval")
    ok = verdict.ok and reason == "completed" and bool(push)
    detail = f"{reason}; {verdict.detail}" + ("" if push else "; no clear push direction")
    return PushedEpisode(index, closed_loop, ok, detail, push, stats)
