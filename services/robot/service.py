"""The robot node on the bus: the simulated arm's control loop, state stream, verbs and events.

Thin on purpose — the behaviour is :class:`services.robot.arm.Robot` (modes, safety, execution,
e-stop) and :mod:`services.robot.teacher` (the simulated teacher); this module moves messages.

One control thread owns the simulation: it steps the :class:`Robot` at the physics rate
(500 Hz simulated), paced to wall time × ``speed`` (``speed=0``: as fast as it goes), publishes
:class:`~shared.messages.RobotState` every 10 ms of simulated time (100 Hz) and turns robot
events into bus events. Queryables run in Zenoh's threads and hand their command to the control
thread (a queue, executed at the start of the next cycle), so the robot is never touched by two
threads; stop and e-stop take effect at the next cycle (≤ 2 ms simulated).

Bus (keys from :mod:`shared.keys`):

- publishes ``robot/state`` (100 Hz), ``robot/progress`` (:class:`ExecutionProgress`), events
  ``EpisodeStarted``/``EpisodeStopped`` around each demonstration and execution,
  ``DemonstrationRecorded`` (t, pose (N, 7), gripper (N), q, the task's frames — task frames,
  :func:`shared.objects.task_frame`, of the object poses at the start — and the scene),
  ``ExecutionStarted``/``Finished``/``Aborted``/``Rejected``, ``EStopTriggered``;
- queryables ``robot/mode`` (:class:`ModeRequest`; ``hold`` also releases an e-stop),
  ``robot/gripper``, ``robot/execute`` (:class:`ExecuteRequest` → :class:`ExecuteReply` with the
  rejection reasons), ``robot/stop``, ``robot/estop``, ``robot/teach`` (:class:`TeachRequest`:
  ``run`` a simulated teacher for N demonstrations, or ``start``/``pause``/``resume``/``stop``/
  ``cancel``/``gripper_open``/``gripper_close`` for a hand-guided one), ``robot/home`` and
  ``robot/sim_scene`` (simulator ground truth, answered from a snapshot, never blocking);
- simulation only (the driver is the MuJoCo simulation): the queryable ``robot/sim_layout``
  (:class:`SimLayoutRequest` → :class:`SimSceneReply`: a new random scene,
  :func:`services.robot.layouts.lay_out`, laid out in the control thread with the arm at home)
  and :class:`GroundTruthScene` events — the simulator's true object poses after each layout and
  0.8 s of simulated time after each execution ends (objects at rest), so outcomes can be judged
  from the recordings by physics;
- subscribes ``robot/target`` (:class:`TargetPose`, streamed targets within 5 cm of the hand):
  tracked in mode ``streaming``; when none arrives for 0.2 s of simulated time the robot holds;
- watches every liveliness token: when the process that commanded the current execution
  disappears, the robot aborts and holds.

The scene at the start of a demonstration comes from perception (``perception/capture``) when
it answers within its timeout, else from the simulator's true object poses, flagged
``ground_truth``. Before asking, the service refreshes what perception syncs its copy of the
world from (the object snapshot of ``robot/sim_scene`` and the joint state): a demonstration's
scene is laid out just before, with no control cycle in between to publish it.

An execution request that names a skill (a predicted trajectory) is brought to rest and slowed
to the limits (:func:`services.robot.timing.prepare_execution`) before the safety checks; a
bare trajectory (``skillweave robot execute FILE``) is checked as sent.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from typing import Any

import numpy as np

from services.robot.arm import Demonstration, ExecutionRejected, Robot, RobotError, RobotEvent
from services.robot.driver import MuJoCoDriver
from services.robot.layouts import LayoutError, lay_out
from services.robot.teacher import TASK_OBJECTS, TASKS, random_task_scene, run_simulated_demonstration
from services.robot.timing import prepare_execution
from services.robot.world import World, home_pose, park_pose
from shared import objects as catalogue
from shared.bus import Bus, BusError
from shared.keys import timeout
from shared.messages import (
    CaptureRequest,
    DemonstrationRecorded,
    Empty,
    EpisodeStarted,
    EpisodeStopped,
    EStopTriggered,
    ExecuteReply,
    ExecuteRequest,
    ExecutionAborted,
    ExecutionFinished,
    ExecutionProgress,
    ExecutionStarted,
    GripperRequest,
    GroundTruthScene,
    ModeRequest,
    NamedFrame,
    Reply,
    RobotState,
    Scene,
    SceneObject,
    SceneReply,
    SimLayoutRequest,
    SimSceneReply,
    StopRequest,
    TargetPose,
    TeachRequest,
)
from shared.messages import ExecutionRejected as ExecutionRejectedEvent

log = logging.getLogger("skillweave.robot")

STATE_PERIOD = 0.01  # s simulated between RobotState messages (100 Hz)
COMMAND_TIMEOUT = 5.0  # s a verb waits for the control thread
LAYOUT_TIMEOUT = 20.0  # s ``robot/sim_layout`` waits for the control thread (a ring layout solves IK)
#: s of simulated time the objects get to come to rest after an execution before they are judged
SETTLE_BEFORE_TRUTH = 0.8
#: s of wall time a refreshed joint state gets to reach perception before a capture is asked for
STATE_REACHES_PERCEPTION = 0.05
DEFAULT_OBJECTS = tuple(catalogue.CATALOGUE)
#: frames of each task in object order (what TP-KMP learns relative to)
TASK_FRAMES: dict[str, tuple[str, ...]] = {
    "grasp_and_place": ("cracker_box", "master_chef_can"),
    "grasp_and_pour": ("cracker_box", "master_chef_can"),
    "insert_ring": ("ring_measurement_unit",),
}
_MODE_NAMES = {
    "hold": "hold",
    "zero_gravity": "zero_gravity",
    "executing": "execute",
    "streaming": "execute",
    "estop": "estop",
}


def scene_from_poses(poses: dict[str, np.ndarray], source: str = "ground_truth") -> Scene:
    objs = []
    for name, pose in poses.items():
        o = catalogue.get(name)
        src: Any = "declared" if not o.detectable else source
        objs.append(
            SceneObject(
                name=name,
                object_class=name,
                pose=np.asarray(pose, float),
                size=np.asarray(o.size),
                confidence=1.0,
                symmetry=o.symmetry,
                source=src,
            )
        )
    return Scene(stamp=time.time(), objects=objs)


class RobotService:
    """The simulated arm on the bus; see the module docstring."""

    def __init__(
        self,
        bus: Bus,
        *,
        objects: Sequence[str] = DEFAULT_OBJECTS,
        timestep: float = 0.002,
        speed: float = 1.0,
        scene_seed: int | None = 0,
        use_perception: bool = True,
    ) -> None:
        self.bus = bus
        self.speed = speed
        self.use_perception = use_perception
        self.world = World(tuple(objects), timestep=timestep)
        self.driver = MuJoCoDriver(self.world)
        if scene_seed is not None:
            self.world.random_scene(
                np.random.default_rng(scene_seed),
                [
                    n
                    for n in ("cracker_box", "master_chef_can", "potted_meat_can")
                    if n in self.world.object_names
                ],
            )
        self.robot = Robot(self.driver)
        #: sim-only verbs and facts (layouts, ground truth) exist when the arm is the simulation
        self.simulated = isinstance(self.driver, MuJoCoDriver)
        self._truth_due: list[tuple[float, str, str]] = []  # (t_sim due, reason, execution id)
        self._commands: queue.Queue[tuple[Callable[[], Any], Future[Any]]] = queue.Queue()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._snapshot: dict[str, np.ndarray] = self.world.object_poses()
        self._last_state_t = -1.0
        self._episode: dict[str, Any] | None = None  # the open episode (demonstration or execution)
        self._exec_episode: dict[str, str] = {}
        self._alive: set[str] = set()
        self.states_published = 0
        self.teach_jobs: queue.Queue[TeachRequest] = queue.Queue()
        self.teach_running = False
        self.robot.on_cycle = self._on_cycle
        self._wall0 = time.monotonic()
        self._sim0 = self.driver.time
        k = bus.keys
        bus.queryable(k.robot_mode, ModeRequest, self._h_mode)
        bus.queryable(k.robot_gripper, GripperRequest, self._h_gripper)
        bus.queryable(k.robot_execute, ExecuteRequest, self._h_execute)
        bus.queryable(k.robot_stop, StopRequest, self._h_stop)
        bus.queryable(k.robot_estop, StopRequest, self._h_estop)
        bus.queryable(k.robot_teach, TeachRequest, self._h_teach)
        bus.queryable(k.robot_home, Empty, self._h_home)
        bus.queryable(k.robot_scene, Empty, self._h_scene)
        if self.simulated:
            bus.queryable(k.robot_sim_layout, SimLayoutRequest, self._h_sim_layout)
        bus.subscribe(k.robot_target, TargetPose, self._on_target, queue_size=100)
        bus.watch_alive(None, self._on_alive)
        self._thread = threading.Thread(target=self._loop, name="robot-control", daemon=True)

    # -- lifetime ------------------------------------------------------------------------------
    def start(self) -> RobotService:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10.0)

    def __enter__(self) -> RobotService:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the control thread --------------------------------------------------------------------
    def _call(self, fn: Callable[[], Any], timeout: float = COMMAND_TIMEOUT) -> Any:
        """Run ``fn`` in the control thread at its next cycle and return its result (or raise)."""
        if threading.current_thread() is self._thread:
            return fn()
        fut: Future[Any] = Future()
        self._commands.put((fn, fut))
        return fut.result(timeout=timeout)

    def _run_commands(self) -> None:
        while True:
            try:
                fn, fut = self._commands.get_nowait()
            except queue.Empty:
                return
            try:
                fut.set_result(fn())
            except Exception as exc:  # noqa: BLE001 - the caller gets the error
                fut.set_exception(exc)

    def _pace(self) -> None:
        if self.speed <= 0:
            return
        ahead = (self.driver.time - self._sim0) / self.speed - (time.monotonic() - self._wall0)
        if ahead > 0.002:
            time.sleep(ahead)
        elif ahead < -0.5:  # fell behind (a slow cycle): do not try to catch up in a burst
            self._wall0 = time.monotonic() - (self.driver.time - self._sim0) / self.speed

    def _on_cycle(self, robot: Robot) -> None:
        """Called by the robot every control cycle (also inside teaching runs)."""
        self._run_commands()
        if self.driver.time - self._last_state_t >= STATE_PERIOD - 1e-9:
            self._last_state_t = self.driver.time
            self._publish_state()
        self._drain_events()
        self._emit_due_truth()
        self._pace()

    def _loop(self) -> None:
        log.info("robot control loop running (%.0f Hz, speed %s)", 1.0 / self.driver.dt, self.speed or "max")
        while not self._stop.is_set():
            try:
                job = self.teach_jobs.get_nowait()
            except queue.Empty:
                job = None
            if job is not None:
                self._run_teach_job(job)
                continue
            self.robot.step()
        self._drain_events()

    # -- state and events ----------------------------------------------------------------------
    def _publish_state(self) -> None:
        s = self.robot.state
        mode = _MODE_NAMES.get(self.robot.mode, "hold")
        if self.robot.recorder is not None:
            mode = "teach"
        ex = self.robot._execution
        msg = RobotState(
            t_sim=s.t,
            q=s.q,
            dq=s.dq,
            tau=s.tau,
            ee_pose=s.ee_pose,
            gripper=float(np.clip(s.gripper_width / 0.08, 0.0, 1.0)),
            mode=mode,  # type: ignore[arg-type]
            execution_id=ex.id if ex is not None else None,
            episode_id=self._episode["id"] if self._episode else self._exec_episode.get(ex.id if ex else ""),
        )
        self.bus.publish(self.bus.keys.robot_state, msg, drop_if_congested=True)
        self.states_published += 1
        with self._lock:
            self._snapshot = self.world.object_poses()

    def _drain_events(self) -> None:
        events, self.robot.events = self.robot.events, []
        for ev in events:
            try:
                self._publish_event(ev)
            except Exception:  # noqa: BLE001 - a bad event must not stop the arm
                log.exception("could not publish %s", ev.kind)

    def _publish_event(self, ev: RobotEvent) -> None:
        d = ev.data
        if ev.kind == "progress":
            self.bus.publish(
                self.bus.keys.robot_progress,
                ExecutionProgress(
                    execution_id=d["execution_id"],
                    fraction=float(d["fraction"]),
                    tracking_error_mm=float(d["tracking_error"]) * 1000,
                    t_sim=self.driver.time,
                ),
                drop_if_congested=True,
            )
        elif ev.kind == "execution_started":
            pass  # published by the execute handler (it knows the skill and point count)
        elif ev.kind == "execution_finished":
            if d["ok"]:
                self.bus.emit(
                    ExecutionFinished(
                        execution_id=d["execution_id"],
                        rms_error_mm=d["rms_error"] * 1000,
                        max_error_mm=d["max_error"] * 1000,
                        duration=d["duration"],
                    )
                )
            else:
                self.bus.emit(ExecutionAborted(execution_id=d["execution_id"], reason=d["reason"]))
            if self.simulated:  # judged once the objects had time to come to rest
                reason = "execution finished" if d["ok"] else "execution aborted"
                self._truth_due.append((self.driver.time + SETTLE_BEFORE_TRUTH, reason, d["execution_id"]))
            ep = self._exec_episode.pop(d["execution_id"], None)
            if ep is not None:
                outcome: Any = "completed" if d["ok"] else "aborted"
                self.bus.emit(EpisodeStopped(episode_id=ep, outcome=outcome, reason=d["reason"]))
                if self._episode and self._episode["id"] == ep:
                    self._episode = None
        elif ev.kind == "estop":
            self.bus.emit(EStopTriggered(source=str(d.get("source", "unknown")), reason="e-stop"))
        elif ev.kind == "mode":
            log.info("mode %s -> %s (%s)", d["previous"], d["mode"], d["reason"])

    # -- simulation only: ground truth and layouts ---------------------------------------------
    def truth_event(self, reason: str, execution_id: str | None = None) -> GroundTruthScene:
        """The simulator's true object poses now (for judging outcomes by physics)."""
        return GroundTruthScene(
            reason=reason,
            execution_id=execution_id,
            t_sim=float(self.driver.time),
            objects=scene_from_poses(self.world.object_poses(), "ground_truth").objects,
        )

    def _emit_due_truth(self) -> None:
        due = self._truth_due
        while due and self.driver.time >= due[0][0]:
            _, reason, ex_id = due.pop(0)
            try:
                self.bus.emit(self.truth_event(reason, ex_id))
            except Exception:  # noqa: BLE001 - never stop the arm for a report
                log.exception("could not publish the ground truth")

    def _h_sim_layout(self, req: SimLayoutRequest) -> Reply:
        if self.teach_running or self.robot.recorder is not None:
            return Reply(ok=False, error="a demonstration is running; lay out the scene after it")
        if self.robot.mode in ("executing", "streaming"):
            return Reply(ok=False, error="the arm is moving; stop it first")

        def do() -> dict[str, np.ndarray]:
            poses = lay_out(self.world, self.robot, req.layout, np.random.default_rng(req.seed))
            self.robot.impedance.posture = self.world.q().copy()
            with self._lock:
                self._snapshot = self.world.object_poses()
            self.bus.emit(self.truth_event("layout"))
            return poses

        try:
            poses = self._call(do, timeout=LAYOUT_TIMEOUT)
        except (LayoutError, RuntimeError) as exc:
            return Reply(ok=False, error=str(exc))
        return SimSceneReply(objects=scene_from_poses(poses, "ground_truth").objects)

    # -- demonstrations ------------------------------------------------------------------------
    def _refresh_for_capture(self) -> None:
        """Publish the world as it is now: a demonstration's scene was laid out just before, and
        no control cycle has stepped since to publish it, so perception (which syncs its copy of
        the world from ``robot/sim_scene`` and the joint state) would otherwise see the previous
        scene."""
        self.robot.state = self.driver.state()
        with self._lock:
            self._snapshot = self.world.object_poses()
        self._publish_state()

    def capture_scene(self) -> tuple[dict[str, np.ndarray], Scene, str]:
        """Object poses at a demonstration's start: perception if it answers, else ground truth."""
        self._refresh_for_capture()
        truth = self.world.object_poses()
        if self.use_perception:
            time.sleep(STATE_REACHES_PERCEPTION)  # the refreshed state reaches perception's subscriber
            try:
                reply = self.bus.get(
                    self.bus.keys.perception_capture,
                    CaptureRequest(),
                    SceneReply,
                    timeout=timeout("perception.capture"),
                )
                if reply.scene is not None and reply.scene.objects:
                    poses: dict[str, np.ndarray] = {
                        o.object_class: np.asarray(o.pose) for o in reply.scene.objects
                    }
                    # declared objects: the simulator knows where it put them
                    for name, pose in truth.items():
                        if not catalogue.get(name).detectable:
                            poses[name] = pose
                    return poses, reply.scene, "perception"
            except BusError as exc:
                log.info("no scene from perception (%s); using the simulator's ground truth", exc)
        return truth, scene_from_poses(truth), "ground_truth"

    def _begin_episode(self, task: str) -> tuple[str, dict[str, np.ndarray], Scene, str]:
        poses, scene, source_name = self.capture_scene()
        source: Any = source_name
        ep = f"demo_{task}_{uuid.uuid4().hex[:8]}"
        self.bus.emit(
            EpisodeStarted(episode_id=ep, kind="demonstration", task=task, scene=scene, scene_source=source)
        )
        self._episode = {
            "id": ep,
            "task": task,
            "poses": poses,
            "scene": scene,
            "source": source,
            "object_poses": {n: np.asarray(p, float).copy() for n, p in poses.items()},
        }
        return ep, poses, scene, source

    def _finish_episode(self, demo: Demonstration | None, outcome: Any, reason: str = "") -> None:
        ep = self._episode
        if ep is None:
            return
        if demo is not None:
            # task frames (shared.objects.task_frame) of the object poses at the start: where the
            # agent will put the frames when it predicts the skill
            obj_poses = ep.get("object_poses", ep["poses"])
            frames = [
                NamedFrame(name=n, pose=catalogue.task_frame(n, obj_poses[n]))
                for n in TASK_FRAMES.get(ep["task"], ())
                if n in obj_poses
            ]
            self.bus.emit(
                DemonstrationRecorded(
                    episode_id=ep["id"],
                    task=ep["task"],
                    t=demo.t,
                    pose=demo.poses,
                    gripper=demo.gripper,
                    q=demo.q,
                    frames=frames,
                    scene=ep["scene"],
                    scene_source=ep["source"],
                )
            )
        self.bus.emit(EpisodeStopped(episode_id=ep["id"], outcome=outcome, reason=reason))  # type: ignore[arg-type]
        self._episode = None

    def _run_teach_job(self, req: TeachRequest) -> None:
        task = str(req.task)
        self.teach_running = True
        try:
            for k in range(req.demos):
                rng = np.random.default_rng([req.seed, k])
                if self.robot.mode == "estop":
                    break
                # a new scene (the arm is reset to home); the index lets a teacher alternate sides
                random_task_scene(self.world, task, rng, demo_index=k)
                self.robot.set_mode("hold")
                ep, poses, _scene, source = self._begin_episode(task)
                try:
                    run = run_simulated_demonstration(
                        self.world,
                        self.driver,
                        self.robot,
                        task,
                        rng,
                        scene={n: poses[n] for n in TASK_OBJECTS[task] if n in poses},
                        scene_ground_truth=source == "ground_truth",
                        on_cycle=self._on_cycle,
                    )
                except Exception as exc:  # noqa: BLE001
                    log.exception("demonstration failed")
                    self.robot.recorder = None  # discard the partial recording
                    self._finish_episode(None, "failed", str(exc))
                    continue
                log.info(
                    "demonstration %d/%d of %s: %s (%s)",
                    k + 1,
                    req.demos,
                    task,
                    "success" if run.success else "FAILED",
                    run.detail,
                )
                self._finish_episode(run.demo, "completed" if run.success else "failed", run.detail)
        finally:
            self.teach_running = False
            self.robot.on_cycle = self._on_cycle

    # -- verbs -----------------------------------------------------------------------------------
    def _h_mode(self, req: ModeRequest) -> Reply:
        def do() -> None:
            if req.mode in ("hold", "idle") and self.robot.mode == "estop":
                self.robot.reset_estop()
            else:
                self.robot.set_mode("hold" if req.mode == "idle" else req.mode)

        self._call(do)
        return Reply()

    def _h_gripper(self, req: GripperRequest) -> Reply:
        self._call(lambda: self.robot.set_gripper(1.0 if req.action == "open" else 0.0))
        return Reply()

    def _h_stop(self, req: StopRequest) -> Reply:
        self._call(self.robot.stop)
        return Reply()

    def _h_estop(self, req: StopRequest) -> Reply:
        self._call(lambda: self.robot.estop(req.source))
        return Reply()

    def _h_execute(self, req: ExecuteRequest) -> Reply:
        tr = req.trajectory

        def do() -> tuple[str, float]:
            t, poses, gripper = self._timed_for_execution(req)
            ex = self.robot.execute(
                t,
                poses,
                gripper,
                commander=req.commander,
                execution_id=req.execution_id,
                retime=req.retime,
            )
            running = self.robot._execution
            return ex, running.sampler.duration if running is not None else float(tr.t[-1] - tr.t[0])

        try:
            ex_id, duration = self._call(do)
        except ExecutionRejected as exc:
            self.bus.emit(ExecutionRejectedEvent(execution_id=req.execution_id, reasons=[str(exc.rejection)]))
            return ExecuteReply(
                ok=False,
                error=str(exc.rejection),
                execution_id=req.execution_id,
                reasons=[str(exc.rejection)],
            )
        except RobotError as exc:
            return ExecuteReply(ok=False, error=str(exc), execution_id=req.execution_id, reasons=[str(exc)])
        if req.commander and req.commander not in self._alive:
            log.warning(
                "execution %s commanded by %r, whose liveliness token is not visible", ex_id, req.commander
            )
        self.bus.emit(
            ExecutionStarted(execution_id=ex_id, skill=req.skill, duration=duration, n_points=len(tr.t))
        )
        if req.episode:
            ep = f"exec_{ex_id}"
            self.bus.emit(
                EpisodeStarted(
                    episode_id=ep,
                    kind="execution",
                    skill=req.skill,
                    scene=scene_from_poses(self.world.object_poses()),
                    scene_source="ground_truth",
                )
            )
            self._exec_episode[ex_id] = ep  # after the start: a state naming it never precedes it
        return ExecuteReply(execution_id=ex_id)

    @staticmethod
    def _timed_for_execution(req: ExecuteRequest) -> tuple[Any, Any, Any]:
        """A skill's prediction brought to rest and slowed to the limits
        (:func:`services.robot.timing.prepare_execution`) instead of being refused for the
        demonstrations' pace; anything else (no skill named, or too malformed to time: the
        checks then say why) as sent."""
        tr = req.trajectory
        t = np.asarray(tr.t, float)
        poses = np.asarray(tr.pose, float)
        gripper = np.asarray(tr.gripper, float)
        if (
            req.skill
            and t.ndim == 1
            and len(t) >= 3
            and poses.shape == (len(t), 7)
            and gripper.shape == (len(t),)
            and np.all(np.isfinite(poses))
            and np.all(np.isfinite(t))
            and np.all(np.diff(t) > 0)
        ):
            before = float(t[-1] - t[0])
            t, poses, gripper = prepare_execution(t, poses, gripper)
            log.info(
                "prediction of %s timed for the limits: %.1f s -> %.1f s", req.skill, before, float(t[-1])
            )
            return t, poses, gripper
        return tr.t, tr.pose, tr.gripper

    def _h_home(self, _req: Empty) -> Reply:
        home = home_pose()

        def do() -> str:
            return self.robot.execute([0.0, 0.5], np.stack([home, home]), [1.0, 1.0], commander=None)

        try:
            ex_id = self._call(do)
        except RobotError as exc:
            return ExecuteReply(ok=False, error=str(exc), reasons=[str(exc)])
        return ExecuteReply(execution_id=ex_id)

    def _h_teach(self, req: TeachRequest) -> Reply:
        if req.verb == "run":
            if req.task not in TASKS:
                return Reply(ok=False, error=f"unknown teaching task {req.task!r}; known: {', '.join(TASKS)}")
            missing = [n for n in TASK_OBJECTS[req.task] if n not in self.world.object_names]
            if missing:
                return Reply(ok=False, error=f"task {req.task} needs {missing} in the simulated world")
            if self.teach_running or self.robot.recorder is not None:
                return Reply(ok=False, error="a demonstration is already running")
            if self.robot.mode == "estop":
                return Reply(ok=False, error="e-stop is active; reset it first (skillweave robot mode hold)")
            self.teach_jobs.put(req)
            return Reply()

        def do() -> None:
            r = self.robot
            if req.verb == "start":
                if req.task is None:
                    raise RobotError("teach start needs a task name")
                if r.recorder is not None:
                    raise RobotError(f"demonstration {r.recorder.demo_id} is already recording")
                if r.mode == "estop" or self.teach_running or r._execution is not None:
                    raise RobotError(f"cannot start a demonstration now (mode {r.mode})")
                _, poses, _, source = self._begin_episode(req.task)
                try:
                    r.start_demonstration(req.task, poses, source == "ground_truth")
                except RobotError as exc:
                    self._finish_episode(None, "failed", str(exc))
                    raise
            elif req.verb in ("pause", "resume"):
                r.pause_demonstration(req.verb == "pause")
            elif req.verb in ("stop", "cancel"):
                demo = r.stop_demonstration(cancel=req.verb == "cancel")
                self._finish_episode(demo, "completed" if demo is not None else "cancelled")
            elif req.verb == "gripper_open":
                r.set_gripper(1.0)
            elif req.verb == "gripper_close":
                r.set_gripper(0.0)

        self._call(do)
        return Reply()

    def _on_target(self, msg: TargetPose) -> None:
        """A streamed target: handed to the control thread without waiting (a stream has no reply)."""

        def do() -> None:
            try:
                self.robot.stream_target(msg.pose, msg.gripper, commander=msg.commander)
            except RobotError as exc:
                log.warning("streamed target refused: %s", exc)

        self._commands.put((do, Future()))

    def _h_scene(self, _req: Empty) -> Reply:
        with self._lock:
            snap = dict(self._snapshot)
        # Fixtures (declared, never detected) are reported even when parked off the table, so a
        # renderer's copy of the world and the fixture's declaration follow where it really is.
        for name in self.world.object_names:
            if name not in snap and not catalogue.get(name).detectable:
                snap[name] = park_pose(name)
        return SimSceneReply(objects=scene_from_poses(snap).objects)

    def _on_alive(self, service: str, alive: bool) -> None:
        if alive:
            self._alive.add(service)
            return
        self._alive.discard(service)
        try:
            hit = self._call(lambda: self.robot.commander_lost(service), timeout=2.0)
        except Exception:  # noqa: BLE001 - closing
            return
        if hit:
            log.warning("commander %s disappeared: holding", service)
