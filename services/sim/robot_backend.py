"""The simulated arm behind the robot service: ``skillweave robot --driver sim`` (the default).

Builds the MuJoCo :class:`~services.sim.world.World` and its :class:`~services.sim.driver.MuJoCoDriver`
and registers what exists only in simulation (see :mod:`services.robot.backend` for the seam):

- ``robot/sim_scene``: the simulator's true object poses, answered from a snapshot taken after
  each published state (never blocking the control thread); fixtures (declared, never detected)
  are reported even when parked, so a renderer's copy of the world follows where they are;
- ``robot/sim_layout`` (:class:`SimLayoutRequest` → :class:`SimSceneReply`): a new random scene
  (:func:`services.sim.layouts.lay_out`, or with ``task`` a teaching scene of that task, its
  file's sampler) laid out in the control thread with the arm at home;
- :class:`GroundTruthScene` events: the true poses after each layout (``reason`` ``layout``, or
  ``teaching layout`` for a task's teaching scene) and 0.8 s of simulated
  time after each execution ends (objects at rest), so outcomes can be judged by physics;
- ``robot/teach run``: the simulated teacher's demonstrations (its hand pushes the arm in zero
  gravity). The teaching client (:mod:`services.robot.teach_client`) drives them one at a time:
  it lays out the task's scene (``robot/sim_layout`` with the task, seed and index), captures it
  (perception, or the layout's ground truth), and asks for one demonstration in it, handing the
  scene; the teacher plans from that scene, as a person plans from what they see. The layout's
  random generator goes on into that demonstration (its variation), so a series draws what it
  drew when the robot laid out and demonstrated in one job. A run without a scene lays out each
  scene itself and records the ground truth.
- the hand of ``robot/guide`` (:mod:`services.robot.guiding`): the person's push applied as
  ``xfrc_applied`` on the end-effector body, as the simulated teacher's hand is.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from services.sim.driver import MuJoCoDriver
from services.sim.layouts import LayoutError, lay_out, scatter
from services.sim.teacher import random_task_scene, run_simulated_demonstration
from services.sim.world import World, park_pose
from shared import objects as catalogue
from shared.messages import Empty, GroundTruthScene, Reply, SimLayoutRequest, SimSceneReply, TeachRequest
from shared.tasks import registry as task_registry

if TYPE_CHECKING:
    from services.robot.service import RobotService

log = logging.getLogger("skillweave.robot.sim")

DEFAULT_OBJECTS = tuple(catalogue.CATALOGUE)
#: s of simulated time the objects get to come to rest after an execution before they are judged
SETTLE_BEFORE_TRUTH = 0.8
#: s ``robot/sim_layout`` waits for the control thread (a ring layout solves IK)
LAYOUT_TIMEOUT = 20.0
#: objects of the initial random scene (those the world holds)
INITIAL_SCENE = ("cracker_box", "master_chef_can", "potted_meat_can")


class SimBackend:
    """The MuJoCo world and arm, and the simulation-only verbs (see the module docstring)."""

    kinematics_factory = "services.sim.driver:kinematics_driver"

    def __init__(
        self, objects: Sequence[str] = DEFAULT_OBJECTS, timestep: float = 0.002, scene_seed: int | None = 0
    ) -> None:
        self.world = World(tuple(objects), timestep=timestep)
        self.driver = MuJoCoDriver(self.world)
        self.object_names = self.world.object_names
        if scene_seed is not None:
            self.world.random_scene(
                np.random.default_rng(scene_seed), [n for n in INITIAL_SCENE if n in self.object_names]
            )
        self._lock = threading.Lock()
        self._snapshot: dict[str, np.ndarray] = self.world.object_poses()
        self._truth_due: list[tuple[float, str, str]] = []  # (t_sim due, reason, execution id)
        #: the teaching scene laid out last: (task, seed, index) and the generator that laid it out,
        #: which the demonstration in it goes on drawing from (``robot/teach run`` with a scene)
        self._staged: tuple[tuple[str, int, int], np.random.Generator] | None = None
        self._service: RobotService | None = None

    @property
    def service(self) -> RobotService:
        if self._service is None:
            raise RuntimeError("the simulation backend is not attached to a robot service")
        return self._service

    # -- RobotBackend ----------------------------------------------------------------------------
    def attach(self, service: RobotService) -> None:
        self._service = service
        k = service.bus.keys
        service.bus.queryable(k.robot_scene, Empty, self._h_scene)
        service.bus.queryable(k.robot_sim_layout, SimLayoutRequest, self._h_sim_layout)

    def on_cycle(self) -> None:
        due = self._truth_due
        while due and self.driver.time >= due[0][0]:
            _, reason, ex_id = due.pop(0)
            try:
                self.service.bus.emit(self.truth_event(reason, ex_id))
            except Exception:  # noqa: BLE001 - never stop the arm for a report
                log.exception("could not publish the ground truth")

    def state_published(self) -> None:
        self.refresh_snapshot()

    def execution_ended(self, execution_id: str, ok: bool) -> None:
        reason = "execution finished" if ok else "execution aborted"
        self._truth_due.append((self.driver.time + SETTLE_BEFORE_TRUTH, reason, execution_id))

    def object_poses(self) -> dict[str, np.ndarray]:
        return self.world.object_poses()

    def teach_refusal(self, req: TeachRequest) -> str | None:
        if req.scene is not None and req.demos != 1:
            return "a teaching run with a scene demonstrates once, in that scene (demos 1)"
        tasks = task_registry()
        if req.task not in tasks:
            return f"unknown teaching task {req.task!r}; known: {', '.join(tasks.names())}"
        spec = tasks.get(str(req.task))
        missing = [n for n in spec.task_objects if n not in self.object_names]
        if missing:
            return f"task {req.task} needs {missing} in the simulated world"
        if spec.path is None and req.verb == "run":
            return f"task {req.task} has no scripted path for the simulated teacher (a person taught it)"
        return None

    def guide_refusal(self) -> str | None:
        return None

    def apply_guide_wrench(self, force: np.ndarray, torque: np.ndarray) -> None:
        """``robot/guide``'s push: the same ``xfrc_applied`` hand as the simulated teacher's."""
        if np.any(force) or np.any(torque):
            self.driver.apply_hand_wrench(force, torque)
        else:
            self.driver.clear_hand_wrench()

    def close(self) -> None:
        self._service = None

    # -- ground truth and layouts ----------------------------------------------------------------
    def refresh_snapshot(self) -> None:
        with self._lock:
            self._snapshot = self.world.object_poses()

    def teaching_rng(self, task: str, seed: int, index: int) -> np.random.Generator:
        """The generator a demonstration of ``task`` (``seed``, ``index``) draws from: the one that
        laid out its scene when that was the last teaching layout, else a fresh one."""
        staged, self._staged = self._staged, None
        if staged is not None and staged[0] == (task, seed, index):
            return staged[1]
        return np.random.default_rng([seed, index])

    def truth_event(self, reason: str, execution_id: str | None = None) -> GroundTruthScene:
        """The simulator's true object poses now (for judging outcomes by physics)."""
        from services.robot.teaching import scene_from_poses

        return GroundTruthScene(
            reason=reason,
            execution_id=execution_id,
            t_sim=float(self.driver.time),
            objects=scene_from_poses(self.world.object_poses(), "ground_truth").objects,
        )

    def _h_scene(self, _req: Empty) -> Reply:
        from services.robot.teaching import scene_from_poses

        with self._lock:
            snap = dict(self._snapshot)
        for name in self.object_names:
            if name not in snap and not catalogue.get(name).detectable:
                snap[name] = park_pose(name)
        return SimSceneReply(objects=scene_from_poses(snap).objects)

    def _h_sim_layout(self, req: SimLayoutRequest) -> Reply:
        from services.robot.arm import RobotError
        from services.robot.service import verb_wait_long
        from services.robot.teaching import scene_from_poses

        svc = self.service
        robot = svc.robot
        if svc.teach_running or robot.recorder is not None:
            return Reply(ok=False, error="a demonstration is running; lay out the scene after it")
        if robot.mode in ("executing", "streaming"):
            return Reply(ok=False, error="the arm is moving; stop it first")
        if robot.mode == "estop" or robot.estop_pending:
            return Reply(ok=False, error="e-stop is active; reset it first (skillweave robot mode hold)")

        task = req.task if not req.objects else None
        if task is not None:
            # a layout of a task's scene (its sampler), also of a task a person taught
            refusal = self.teach_refusal(TeachRequest(verb="start", task=task))
            if refusal is not None:
                return Reply(ok=False, error=refusal)
        stray = [n for n in req.objects if n not in self.object_names]
        if stray:
            return Reply(
                ok=False, error=f"no {stray} in the simulated world; it holds {', '.join(self.object_names)}"
            )

        def do() -> dict[str, np.ndarray]:
            if robot.mode in ("executing", "streaming") or robot.recorder is not None or svc.teach_running:
                raise RobotError("the arm is moving or a demonstration runs; lay out the scene after it")
            if req.objects:
                with svc.long("sim_layout"):
                    poses = scatter(
                        self.world, robot, list(dict.fromkeys(req.objects)), np.random.default_rng(req.seed)
                    )
            elif task is None:
                with svc.long("sim_layout"):
                    poses = lay_out(self.world, robot, req.layout, np.random.default_rng(req.seed))
                robot.impedance.posture = self.world.q().copy()
            else:
                self._staged = None
                rng = np.random.default_rng([req.seed, req.index])
                with svc.long("laying out a teaching scene"):
                    # the index lets a teacher alternate sides (a pour is shown on both in turn)
                    random_task_scene(self.world, task, rng, demo_index=req.index)
                robot.set_mode("hold")
                poses = self.world.object_poses()
                self._staged = ((task, req.seed, req.index), rng)
            # what a camera sees now is the new scene: publish the state before anyone asks
            svc.refresh_state()
            svc.bus.emit(self.truth_event("layout" if task is None else "teaching layout"))
            return poses

        try:
            poses = svc.call(do, timeout=min(LAYOUT_TIMEOUT, verb_wait_long("robot.sim_layout")))
        except (LayoutError, RuntimeError) as exc:
            return Reply(ok=False, error=str(exc))
        return SimSceneReply(objects=scene_from_poses(poses, "ground_truth").objects)

    # -- the simulated teacher -------------------------------------------------------------------
    def run_teach_job(self, req: TeachRequest) -> None:
        """The demonstrations of ``req`` in the control thread: once in the scene as laid out, with
        the scene the caller captured (``req.scene``), or each in a new scene of its own."""
        from services.robot.arm import RobotError
        from services.robot.teaching import TeachAborted

        svc = self.service
        task = str(req.task)
        svc.teach_running = True
        try:
            for k in range(req.index, req.index + req.demos):
                if svc.robot.mode == "estop" or svc.robot.estop_pending:
                    break
                last = k == req.index + req.demos - 1
                if req.scene is not None:
                    rng = self.teaching_rng(task, req.seed, k)
                else:
                    rng = np.random.default_rng([req.seed, k])
                    # a new scene (the arm is reset to home); the index lets a teacher alternate sides
                    with svc.long("laying out a teaching scene"):
                        random_task_scene(self.world, task, rng, demo_index=k)
                svc.robot.set_mode("hold")
                ep, poses, _scene, source = svc.begin_episode(task, req.scene, req.scene_source)
                try:
                    run = run_simulated_demonstration(
                        self.world,
                        self.driver,
                        svc.robot,
                        task,
                        rng,
                        scene={n: poses[n] for n in task_registry().get(task).task_objects if n in poses},
                        scene_ground_truth=source == "ground_truth",
                        on_cycle=svc.on_cycle,
                    )
                except TeachAborted:
                    raise
                except Exception as exc:  # noqa: BLE001
                    log.exception("demonstration failed")
                    svc.robot.recorder = None  # discard the partial recording
                    svc.teach_running = not last  # a caller may lay out the next scene once told
                    svc.finish_episode(None, "failed", str(exc))
                    continue
                log.info(
                    "demonstration %d of %s: %s (%s)",
                    k + 1,
                    task,
                    "success" if run.success else "FAILED",
                    run.detail,
                )
                svc.teach_running = not last
                svc.finish_episode(run.demo, "completed" if run.success else "failed", run.detail)
        except (TeachAborted, RobotError) as exc:
            log.warning("teaching run stopped: %s", exc)
            svc.robot.recorder = None
            self.driver.clear_hand_wrench()
            svc.finish_episode(None, "aborted", f"teaching stopped: {exc}")
        finally:
            svc.teach_running = False
            svc.robot.on_cycle = svc.on_cycle


def make_backend(**options: Any) -> SimBackend:
    """``--driver sim``: the simulated iiwa (options: ``objects``, ``timestep``, ``scene_seed``)."""
    return SimBackend(**options)
