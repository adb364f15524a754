"""The whole loop in one process: simulated world, perception, teaching, skills, execution, judging.

Why in-process: ``skillweave eval`` runs dozens of episodes, and every bus hop would only add
latency to what is the same code path — the plain modules the services are thin nodes over:
:class:`~services.sim.world.World` + :class:`~services.robot.arm.Robot` (impedance control,
safety checks before motion), :class:`~services.perception.system.PerceptionSystem` (the real
RGB-D pipeline on an image rendered from a synchronised copy of the world), the skill library
(TP-KMP fit/predict) and the simulated teacher. The physics is the referee: success is judged
from the simulator's true object poses and contacts by the one judge (:mod:`shared.judge`) with the
predicates of the task's file (``tasks/*.yaml``, its ``success.eval`` set), never from what the
program believes it did. What a task is (skill, frames, world, demonstrations) is the registry's
(:mod:`shared.tasks`).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared import objects as catalogue
from shared.judge import judge
from shared.tasks import TaskSpec, get_task, registry

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering for the camera (no display here)

log = logging.getLogger("skillweave.demo")

FloatArray = NDArray[np.float64]


class EvalError(RuntimeError):
    """The evaluation cannot run as asked (unknown skill, nothing taught...)."""


@dataclass
class EpisodeResult:
    index: int
    success: bool
    reason: str  # "success" or a short failure category
    detail: str
    scene: dict[str, list[float]] = field(default_factory=dict)
    perceived: dict[str, list[float]] = field(default_factory=dict)
    seconds: float = 0.0

    def to_json(self) -> dict[str, Any]:
        out = dict(self.__dict__)
        out["success"] = bool(self.success)
        out["seconds"] = round(float(self.seconds), 2)
        return out


class SimBench:
    """A world, an arm, a camera and perception on one process (see the module docstring)."""

    def __init__(
        self, objects: Sequence[str], perception: bool = True, calibration: Path | None = None
    ) -> None:
        from services.robot.arm import Robot
        from services.sim.driver import MuJoCoDriver
        from services.sim.world import World

        self.world = World(tuple(objects))
        self.driver = MuJoCoDriver(self.world)
        self.robot = Robot(self.driver)
        self.use_perception = perception
        self._system: Any = None
        self._calibration_path = calibration

    # -- perception ----------------------------------------------------------------------
    def _perception(self) -> Any:
        if self._system is None:
            from services.perception.system import PerceptionSystem, obtain_calibration
            from services.sim.camera import SimulatedCamera

            cam = SimulatedCamera(objects=self.world.object_names)
            cal = obtain_calibration(self._calibration_path)
            self._system = PerceptionSystem(cam, cal, [])
        return self._system

    def perceive(self) -> dict[str, FloatArray]:
        """Object poses as the robot would know them: detected by the RGB-D pipeline, the
        measurement unit declared (its pose is configuration, not perception)."""
        truth = self.world.object_poses()
        if not self.use_perception:
            return truth
        from services.perception.declared import DeclaredObject

        system = self._perception()
        system.set_declared(
            [
                DeclaredObject(n, n, np.asarray(p, float))
                for n, p in truth.items()
                if not catalogue.get(n).detectable
            ]
        )
        cam = system.camera
        cam.sync(q=self.world.q(), gripper=self.world.gripper_width() / 0.08, objects=truth)
        scene = system.capture().scene
        poses: dict[str, FloatArray] = {}
        for o in scene.objects:
            if o.object_class in catalogue.CATALOGUE and o.object_class not in poses:
                poses[o.object_class] = np.asarray(o.pose, float)
        return poses

    # -- teaching ------------------------------------------------------------------------
    def teach(self, task: str, n: int, seed: int, progress: Callable[[str], None] | None = None) -> list[Any]:
        """``n`` simulated kinesthetic demonstrations of ``task``, perception posing the scene."""
        from services.sim.teacher import random_task_scene, run_simulated_demonstration

        spec = get_task(task)
        runs: list[Any] = []
        k = 0
        attempts = 0
        while len(runs) < n:
            if attempts >= 3 * n:
                raise EvalError(f"only {len(runs)} of {n} demonstrations of {task} succeeded")
            rng = np.random.default_rng([seed, k])
            k += 1
            attempts += 1
            # the how-manieth accepted demonstration: a pour is shown on both sides in turn
            random_task_scene(self.world, spec, rng, demo_index=len(runs))
            self.robot.set_mode("hold")
            perceived = self.perceive()
            missing = [o for o in spec.frames if o not in perceived]
            if missing:
                if progress:
                    progress(f"  demonstration scene {k}: perception did not find {missing}; new scene")
                continue
            scene = {o: perceived[o] for o in spec.task_objects if o in perceived}
            run = run_simulated_demonstration(
                self.world, self.driver, self.robot, spec, rng, scene=scene, scene_ground_truth=False
            )
            if progress:
                progress(
                    f"  demonstration {len(runs) + 1}/{n} of {task}: "
                    f"{'ok' if run.success else 'FAILED'} ({run.detail})"
                )
            if run.success:
                runs.append(run)
        return runs


def demonstrations_from_runs(task: str, runs: Sequence[Any]) -> list[Any]:
    """TP-KMP demonstrations: their frames are the skill engine's task frames of the task's
    objects as perceived at the start (:func:`services.skills.scene_frames.frames_from_poses`,
    the rule the skills service applies to a recorded demonstration's scene)."""
    from services.skills.scene_frames import frame_objects, frames_from_poses
    from services.skills.tpkmp import Demonstration

    frames = frame_objects(task)
    out = []
    for r in runs:
        d = r.demo
        out.append(
            Demonstration.create(
                d.t,
                d.poses,
                frames_from_poses(frames, r.scene, what=f"demonstration {d.demo_id}"),
                d.gripper,
                frame_names=frames,
                episode_id=d.demo_id,
                task=task,
            )
        )
    return out


def execute_prediction(
    bench: SimBench,
    t: FloatArray,
    poses: FloatArray,
    gripper: FloatArray,
    feed: Callable[[], None] | None = None,
    timeout: float = 60.0,
) -> str:
    """Run a predicted trajectory through the robot's safety checks and controller.

    ``feed`` (from :func:`services.sim.teacher.run_tracker`) is called every control cycle: it
    tracks the largest lift and tilt the judge needs. Returns ``"completed"``,
    ``"rejected: ..."`` or the abort reason.
    """
    from services.robot.arm import ExecutionRejected

    robot = bench.robot

    def cycle(_r: Any) -> None:
        if feed is not None:
            feed()

    try:
        robot.execute(t, poses, gripper, commander=None)
    except ExecutionRejected as exc:
        return f"rejected: {exc.rejection}"
    previous = robot.on_cycle
    robot.on_cycle = cycle
    t_end = bench.driver.time + timeout
    try:
        while robot.mode == "executing" and bench.driver.time < t_end:
            robot.step()
        robot.run_for(0.5)
    finally:
        robot.on_cycle = previous
    res = robot.last_result
    if res is None:
        return "timeout"
    return "completed" if res.ok else f"aborted: {res.reason}"


def random_eval_scene(bench: SimBench, task: str, rng: np.random.Generator) -> dict[str, FloatArray]:
    """A novel scene: the task file's ``eval_layout`` (wider placements and yaws than the
    demonstrations, inside the workspace), else its teacher's scene sampler."""
    from services.sim.layouts import lay_out
    from services.sim.teacher import random_task_scene, task_spec

    spec = task_spec(task)
    if spec.eval_layout is None:
        random_task_scene(bench.world, spec, rng)
        return bench.world.object_poses()
    # a held object is put in the gripper by the layout, which needs the robot for it
    robot = bench.robot if spec.objects.held else None
    return lay_out(bench.world, robot, spec.eval_layout, rng)


def classify(reason: str, ok: bool, detail: str) -> str:
    if ok:
        return "success"
    if reason.startswith("rejected"):
        return "rejected by safety checks"
    if reason.startswith("aborted"):
        return "aborted (" + reason.split(":", 1)[1].strip().split(" ")[0] + " ...)"
    if reason != "completed":
        return reason
    return "task not achieved"


def _skill_frames(perceived: Mapping[str, FloatArray], objects: Sequence[str]) -> FloatArray | str:
    """The skill's frames (the skill engine's task frames of the perceived objects, in order,
    as prediction takes them), or what was not detected or could not be a frame."""
    from services.skills.errors import FrameError
    from services.skills.scene_frames import frames_from_poses

    missing = [o for o in objects if o not in perceived]
    if missing:
        return f"not detected: {missing}"
    try:
        return frames_from_poses(objects, perceived, what="the perceived scene")
    except FrameError as exc:
        return f"not a frame: {exc}"


def run_episode(bench: SimBench, task: str, skill: Any, index: int, seed: int) -> EpisodeResult:
    """One evaluation episode of a single-task skill on a new scene, judged by the task's
    ``success.eval`` predicates."""
    from services.sim.teacher import judge_run, run_tracker

    spec = get_task(task)
    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, 10_000 + index])
    truth = random_eval_scene(bench, task, rng)
    bench.robot.set_mode("hold")
    perceived = bench.perceive()
    scene_json = {k: np.round(v, 4).tolist() for k, v in truth.items()}
    frames = _skill_frames(perceived, spec.frames)
    if isinstance(frames, str):
        return EpisodeResult(
            index, False, "perception missed an object", frames, scene_json, {}, time.perf_counter() - t0
        )
    pred = skill.predict(frames)
    from services.robot.timing import prepare_execution

    t_exec, p_exec, g_exec = prepare_execution(pred.t, pred.poses, pred.gripper)
    # the largest lift of the first task object, the tilt over a container: tracked every cycle
    tracker, feed = run_tracker(bench.world, spec.judge_set("eval"), extra=spec.task_objects[:1])
    reason = execute_prediction(bench, t_exec, p_exec, g_exec, feed)
    verdict = judge_run(bench.world, spec, truth, tracker, "eval")
    ok, detail = verdict.ok and reason == "completed", verdict.detail
    return EpisodeResult(
        index,
        ok,
        classify(reason, ok, detail),
        f"{reason}; {detail}",
        scene_json,
        {k: np.round(v, 4).tolist() for k, v in perceived.items()},
        time.perf_counter() - t0,
    )


def task_schema(task: str | TaskSpec) -> Any:
    """The schema a person's description of ``task`` gives (the demo's offline schema generation)."""
    from services.agent.schema_gen import schema_from_description

    spec = task if isinstance(task, TaskSpec) else get_task(task)
    return schema_from_description(spec.skill, spec.description, spec.schema_fields())


def train(task: str, demos: Sequence[Any], library: Path, name: str | None = None, **hyper: Any) -> Any:
    from services.skills.library import train_skill

    return train_skill(
        library,
        name or get_task(task).skill,
        demos,
        schema=task_schema(task),
        overwrite=True,
        provenance={"task": task},
        **hyper,
    )


#: The explicit combination of the demo: the grasp frame of grasp-and-place, then insert-ring.
COMBINED_SOURCES = [
    ("SkillGraspAndPlace", "self.object_to_grasp"),
    ("SkillInsertRing", "self.measurement_unit"),
]
COMBINED_NAME = "SkillGraspAndInsertRing"


def combined_tasks() -> tuple[str, ...]:
    """The registry's tasks that teach :data:`COMBINED_SOURCES`' skills, in source order (the last
    one's judges judge the combination: it ends the motion)."""
    reg = registry()
    found = [reg.by_skill(skill) for skill, _ in COMBINED_SOURCES]
    missing = [s for (s, _), t in zip(COMBINED_SOURCES, found, strict=True) if t is None]
    if missing:
        raise EvalError(f"no task of {reg.folder} teaches {', '.join(missing)} (the combination's sources)")
    return tuple(t.name for t in found if t is not None)


COMBINED_OBJECTS = ("bearing_ring", "ring_measurement_unit")
#: the world of the combined skill's episodes: the ring lies on its holder, the box tasks' objects
#: are there to teach grasp-and-place
COMBINED_WORLD = ("cracker_box", "master_chef_can", "bearing_ring", "ring_measurement_unit", "ring_holder")


def run_combined_episode(bench: SimBench, skill: Any, index: int, seed: int) -> EpisodeResult:
    """One episode of the combined skill: pick the ring from its holder, insert it in the unit."""
    from services.robot.timing import prepare_execution
    from services.sim.layouts import lay_out
    from services.sim.teacher import judge_run, run_tracker

    ring = get_task(combined_tasks()[-1])

    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, 20_000 + index])
    truth = lay_out(bench.world, bench.robot, "ring", rng)
    perceived = bench.perceive()
    scene_json = {k: np.round(v, 4).tolist() for k, v in truth.items()}
    frames = _skill_frames(perceived, COMBINED_OBJECTS)
    if isinstance(frames, str):
        return EpisodeResult(
            index, False, "perception missed an object", frames, scene_json, {}, time.perf_counter() - t0
        )
    pred = skill.predict(frames)
    t_exec, p_exec, g_exec = prepare_execution(pred.t, pred.poses, pred.gripper)
    held = str(ring.objects.held)
    tracker, feed = run_tracker(bench.world, (), extra=(held,))
    reason = execute_prediction(bench, t_exec, p_exec, g_exec, feed)
    # seated as the demo's turn 6 judges it (``live``) and on all three points (``demonstration``)
    seated = judge(ring.judge_set("live"), bench.world.object_poses(), truth)
    contacts = judge_run(bench.world, ring, truth, tracker, "demonstration")
    where, detail = seated.detail, contacts.detail
    lifted = tracker.max_z[held] - truth[held][2]
    ok = reason == "completed" and seated.ok and contacts.ok
    return EpisodeResult(
        index,
        ok,
        classify(reason, ok, detail),
        f"{reason}; ring lifted {lifted * 1000:.0f} mm; {where}; {detail}",
        scene_json,
        {k: np.round(v, 4).tolist() for k, v in perceived.items()},
        time.perf_counter() - t0,
    )
