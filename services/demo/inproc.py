"""The whole loop in one process: simulated world, perception, teaching, skills, execution, judging.

Why in-process: ``skillweave eval`` runs dozens of episodes, and every bus hop would only add
latency to what is the same code path — the plain modules the services are thin nodes over:
:class:`~services.sim.world.World` + :class:`~services.robot.arm.Robot` (impedance control,
safety checks before motion), :class:`~services.perception.system.PerceptionSystem` (the real
RGB-D pipeline on an image rendered from a synchronised copy of the world), the skill library
(TP-KMP fit/predict) and the simulated teacher. The physics is the referee: success is judged
from the simulator's true object poses and contacts (:func:`services.robot.teacher.task_success`),
never from what the program believes it did.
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

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering for the camera (no display here)

log = logging.getLogger("skillweave.demo")

FloatArray = NDArray[np.float64]

#: Skill name of each teaching task, the frames (object order) it is learned relative to.
SKILL_OF_TASK: dict[str, str] = {
    "grasp_and_place": "SkillGraspAndPlace",
    "grasp_and_pour": "SkillGraspAndPour",
    "insert_ring": "SkillInsertRing",
}
TASK_FRAMES: dict[str, tuple[str, ...]] = {
    "grasp_and_place": ("cracker_box", "master_chef_can"),
    "grasp_and_pour": ("cracker_box", "master_chef_can"),
    "insert_ring": ("ring_measurement_unit",),
}
#: Objects present in the simulated world of each task (the rest of the catalogue is not built).
WORLD_OBJECTS: dict[str, tuple[str, ...]] = {
    "grasp_and_place": ("cracker_box", "master_chef_can", "potted_meat_can"),
    "grasp_and_pour": ("cracker_box", "master_chef_can", "potted_meat_can"),
    "insert_ring": ("bearing_ring", "ring_measurement_unit"),
}
#: Demonstrations per task (thesis chapter 5).
DEFAULT_DEMOS: dict[str, int] = {"grasp_and_place": 4, "grasp_and_pour": 4, "insert_ring": 6}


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
        self.pour_tilt = 0.0  # degrees, the box's largest tilt over the container in the last execution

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
        from services.robot.teacher import TASK_OBJECTS, random_task_scene, run_simulated_demonstration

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
            random_task_scene(self.world, task, rng, demo_index=len(runs))
            self.robot.set_mode("hold")
            perceived = self.perceive()
            missing = [o for o in TASK_FRAMES[task] if o not in perceived]
            if missing:
                if progress:
                    progress(f"  demonstration scene {k}: perception did not find {missing}; new scene")
                continue
            scene = {o: perceived[o] for o in TASK_OBJECTS[task] if o in perceived}
            run = run_simulated_demonstration(
                self.world, self.driver, self.robot, task, rng, scene=scene, scene_ground_truth=False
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
    """TP-KMP demonstrations (frames = the task's objects as perceived at the start)."""
    from services.skills.tpkmp import Demonstration

    out = []
    for r in runs:
        d = r.demo
        out.append(
            Demonstration.create(
                d.t,
                d.poses,
                [catalogue.task_frame(o, r.scene[o]) for o in TASK_FRAMES[task]],
                d.gripper,
                frame_names=TASK_FRAMES[task],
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
    watched: str | None = None,
    timeout: float = 60.0,
    pour_over: str | None = None,
) -> tuple[str, float]:
    """Run a predicted trajectory through the robot's safety checks and controller.

    Returns ``(reason, max_height_of_watched)``: ``"completed"``, ``"rejected: ..."`` or the
    abort reason.
    """
    from services.robot.arm import ExecutionRejected

    robot, world = bench.robot, bench.world
    max_z = [world.object_pose(watched)[2] if watched else 0.0]
    bid = world.model.body(watched).id if watched else -1

    over = world.object_pose(pour_over)[:2] if pour_over else None
    bench.pour_tilt = 0.0

    def cycle(_r: Any) -> None:
        if bid >= 0:
            max_z[0] = max(max_z[0], float(world.data.xpos[bid][2]))
            if over is not None:
                # tilt of the box's up axis, counted while its centre is over the container
                R = world.data.xmat[bid].reshape(3, 3)
                c = world.data.xipos[bid]
                if np.hypot(*(c[:2] - over)) < 0.12:
                    tilt = float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0))))
                    bench.pour_tilt = max(bench.pour_tilt, tilt)

    try:
        robot.execute(t, poses, gripper, commander=None)
    except ExecutionRejected as exc:
        return f"rejected: {exc.rejection}", max_z[0]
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
        return "timeout", max_z[0]
    return ("completed" if res.ok else f"aborted: {res.reason}"), max_z[0]


def random_eval_scene(bench: SimBench, task: str, rng: np.random.Generator) -> dict[str, FloatArray]:
    """A novel scene: wider placements and yaws than the demonstrations, inside the workspace."""
    from services.sim.layouts import lay_out, pour_scene

    if task == "grasp_and_pour":
        bench.world.reset_arm()
        return pour_scene(bench.world, rng)
    layout = {"insert_ring": "ring_in_gripper", "grasp_and_place": "box_cans"}[task]
    return lay_out(bench.world, bench.robot if task == "insert_ring" else None, layout, rng)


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


def _task_frames(perceived: Mapping[str, FloatArray], objects: Sequence[str]) -> list[FloatArray] | str:
    """The skill's frames (task frames of the perceived objects, in order), or what was not detected."""
    missing = [o for o in objects if o not in perceived]
    if missing:
        return f"not detected: {missing}"
    return [catalogue.task_frame(o, perceived[o]) for o in objects]


def run_episode(bench: SimBench, task: str, skill: Any, index: int, seed: int) -> EpisodeResult:
    """One evaluation episode of a single-task skill on a new scene."""
    from services.robot.teacher import task_success

    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, 10_000 + index])
    truth = random_eval_scene(bench, task, rng)
    bench.robot.set_mode("hold")
    perceived = bench.perceive()
    scene_json = {k: np.round(v, 4).tolist() for k, v in truth.items()}
    frames = _task_frames(perceived, TASK_FRAMES[task])
    if isinstance(frames, str):
        return EpisodeResult(index, False, "perception missed an object", frames, scene_json, {},
                             time.perf_counter() - t0)
    pred = skill.predict(frames)
    watched = {"insert_ring": "bearing_ring"}.get(task, "cracker_box")
    from services.robot.timing import prepare_execution

    t_exec, p_exec, g_exec = prepare_execution(pred.t, pred.poses, pred.gripper)
    reason, max_z = execute_prediction(
        bench,
        t_exec,
        p_exec,
        g_exec,
        watched,
        pour_over="master_chef_can" if task == "grasp_and_pour" else None,
    )
    # for the pour: the largest tilt counted while the box was over the can (tracked above)
    ok, detail = task_success(bench.world, task, truth, max_z, bench.pour_tilt)
    if task == "grasp_and_pour":
        ok, detail = pour_success(bench, truth, ok, detail, pred)
    ok = ok and reason == "completed"
    return EpisodeResult(
        index,
        ok,
        classify(reason, ok, detail),
        f"{reason}; {detail}",
        scene_json,
        {k: np.round(v, 4).tolist() for k, v in perceived.items()},
        time.perf_counter() - t0,
    )


def pour_success(
    bench: SimBench, truth: Mapping[str, FloatArray], ok: bool, detail: str, pred: Any
) -> tuple[bool, str]:
    """Poured: the box was tilted past 90° while over the can (tracked during execution)."""
    tilt = bench.pour_tilt
    return ok and tilt > 90.0, f"{detail}; max tilt over the can {tilt:.0f}°"


def task_schema(task: str) -> Any:
    """The schema a person's description of ``task`` gives (the demo's offline schema generation)."""
    from services.agent.schema_gen import schema_from_description
    from services.demo.main_job import TEACH_PLAN

    plan = TEACH_PLAN[task]
    return schema_from_description(plan["skill"], plan["explanation"], plan["fields"])


def train(task: str, demos: Sequence[Any], library: Path, name: str | None = None, **hyper: Any) -> Any:
    from services.skills.library import train_skill

    return train_skill(
        library,
        name or SKILL_OF_TASK[task],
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
COMBINED_OBJECTS = ("bearing_ring", "ring_measurement_unit")
#: the world of the combined skill's episodes: the ring lies on its holder, the box tasks' objects
#: are there to teach grasp-and-place
COMBINED_WORLD = ("cracker_box", "master_chef_can", "bearing_ring", "ring_measurement_unit", "ring_holder")


def run_combined_episode(bench: SimBench, skill: Any, index: int, seed: int) -> EpisodeResult:
    """One episode of the combined skill: pick the ring from its holder, insert it in the unit."""
    from services.demo.main_job import judge_seated
    from services.robot.teacher import task_success
    from services.robot.timing import prepare_execution
    from services.sim.layouts import lay_out

    t0 = time.perf_counter()
    rng = np.random.default_rng([seed, 20_000 + index])
    truth = lay_out(bench.world, bench.robot, "ring", rng)
    perceived = bench.perceive()
    scene_json = {k: np.round(v, 4).tolist() for k, v in truth.items()}
    frames = _task_frames(perceived, COMBINED_OBJECTS)
    if isinstance(frames, str):
        return EpisodeResult(index, False, "perception missed an object", frames, scene_json, {},
                             time.perf_counter() - t0)
    pred = skill.predict(frames)
    t_exec, p_exec, g_exec = prepare_execution(pred.t, pred.poses, pred.gripper)
    reason, max_z = execute_prediction(bench, t_exec, p_exec, g_exec, "bearing_ring")
    seated, where = judge_seated(bench.world.object_poses())
    contacts, detail = task_success(bench.world, "insert_ring", truth, max_z)
    lifted = max_z - truth["bearing_ring"][2]
    ok = reason == "completed" and seated and contacts
    return EpisodeResult(
        index,
        ok,
        classify(reason, ok, detail),
        f"{reason}; ring lifted {lifted * 1000:.0f} mm; {where}; {detail}",
        scene_json,
        {k: np.round(v, 4).tolist() for k, v in perceived.items()},
        time.perf_counter() - t0,
    )
