"""The robot node on the bus: the simulated arm's control loop, state stream, verbs and events.

Thin on purpose — the behaviour is :class:`services.robot.arm.Robot` (modes, safety, execution,
e-stop) and :mod:`services.robot.teacher` (the simulated teacher); this module moves messages.

One control thread owns the simulation: it steps the :class:`Robot` at the physics rate
(500 Hz simulated), paced to wall time × ``speed`` (``speed=0``: as fast as it goes), publishes
:class:`~shared.messages.RobotState` every 10 ms of simulated time (100 Hz) and turns robot
events into bus events. Queryables run in Zenoh's threads and hand their command to the control
thread (a queue, executed at the next cycle), so the robot is never touched by two threads.
Nothing slow runs on the control thread while the arm is under control:

- **E-stop and stop** set a thread-safe flag (:meth:`Robot.request_estop`) that the very next
  step applies before it computes a torque (≤ 2 ms simulated); the verb answers once it has
  been applied (measured with a worst-case request being prepared: see ``tests/robot``). While
  the control thread is in a long job that does not move the arm under control (a
  ``sim_layout``, laying out a teaching scene) the verb answers as soon as the flag is set,
  every command is refused from then on, and the flag is applied before the next control cycle.
- **Executions are prepared in a worker thread** (``robot-prepare``, one request at a time):
  hard limits first (points, duration, bytes: :mod:`services.robot.safety`), then retiming, the
  safety checks with IK along the path on a detached copy of the kinematics, the tabulated
  reference. The control thread only swaps in the prepared execution, refusing it when the arm
  moved since the check started (then it is checked once more) or the e-stop is on. Each
  request carries a deadline (its caller's ``reply_timeout``, which :meth:`shared.bus.Bus.get`
  fills in, less :data:`REPLY_MARGIN_S`; :data:`EXECUTE_DEADLINE_S` when absent): a request
  not started by then is cancelled and answered ``expired``, and is never
  started later; e-stop and stop cancel what is being prepared.
- **Queued commands carry deadlines too**: a verb's command not taken by the control thread
  within the verb's wait (its :data:`shared.keys.TIMEOUTS` less :data:`VERB_MARGIN_S`) is
  dropped, and its caller told so; it never runs after the caller gave up.
- A demonstration's perception capture (up to 10 s) runs in another thread while the control
  thread keeps stepping (holding the arm).

**Commanders.** A motion (``robot/execute``, ``robot/target``) must name as ``commander`` a
service whose liveliness token is on the bus (callers pass their own ``Bus`` service name);
``""`` or a name nobody holds is refused, so every motion has someone the robot watches.
``robot/home`` carries no commander: it is accepted unsupervised only as a short move (within
:data:`HOME_UNSUPERVISED_M` and :data:`HOME_UNSUPERVISED_RAD` of home, at most ~3 s at the
0.1 m/s approach); ``skillweave robot home`` sends a supervised execution instead.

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

import contextlib
import functools
import logging
import queue
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from services.robot.arm import (
    ExecutionRejected,
    PreparedExecution,
    RecordedDemonstration,
    Robot,
    RobotError,
    RobotEvent,
)
from services.robot.driver import MuJoCoDriver
from services.robot.layouts import LayoutError, lay_out
from services.robot.preparer import Preparer, PrepareRefused
from services.robot.safety import Cancelled, Rejection, check_request_size
from services.robot.teacher import TASK_OBJECTS, TASKS, random_task_scene, run_simulated_demonstration
from services.robot.timing import prepare_execution
from services.robot.trajectory import MAX_COORDINATE, QUATERNION_NORM_TOLERANCE
from services.robot.world import World, home_pose, park_pose
from shared import objects as catalogue
from shared.bus import Bus, BusError
from shared.geometry import quat_angle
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
    StateReply,
    StopRequest,
    TargetPose,
    TeachRequest,
)
from shared.messages import ExecutionRejected as ExecutionRejectedEvent

log = logging.getLogger("skillweave.robot")

STATE_PERIOD = 0.01  # s simulated between RobotState messages (100 Hz)
COMMAND_TIMEOUT = 5.0  # s a verb waits for the control thread at most
#: s a verb's server side leaves of its caller's timeout (shared.keys.TIMEOUTS): a command not
#: taken by the control thread by then is dropped before the caller gives up, never run later
VERB_MARGIN_S = 0.5
LAYOUT_TIMEOUT = 20.0  # s ``robot/sim_layout`` waits for the control thread (a ring layout solves IK)
#: s after a ``robot/execute`` request arrived by which it must have started or it is refused
#: (``expired``) and dropped: inside the 5 s callers wait by default (``TIMEOUTS["robot.execute"]``)
EXECUTE_DEADLINE_S = timeout("robot.execute") - 1.0
#: s before the caller's own timeout (``ExecuteRequest.reply_timeout``) by which the robot has
#: answered: a request not started by then is refused, so no caller is told "timeout" while its
#: motion starts later
REPLY_MARGIN_S = 1.0
#: s the robot waits at most to start a request, whatever its caller is ready to wait
MAX_START_WAIT_S = 30.0


def start_within(reply_timeout: float | None) -> float:
    """s after its arrival by which an execute request must have started, else it never does."""
    if reply_timeout is None:
        return EXECUTE_DEADLINE_S
    return min(max(reply_timeout - REPLY_MARGIN_S, 0.05), MAX_START_WAIT_S)


#: s the e-stop / stop verb waits for the control loop to apply the flag before answering
#: (one cycle is 2 ms; a loaded machine takes longer, and the flag is set whatever happens)
ESTOP_ACK_WAIT_S = 0.04
#: s the execute verb waits for a liveliness query when the commander's token was not seen yet
COMMANDER_QUERY_S = 0.5
#: ``robot/home`` (no commander) is accepted only as a short move: within this of home
HOME_UNSUPERVISED_M = 0.15
HOME_UNSUPERVISED_RAD = float(np.deg2rad(30.0))
#: s: the GIL switch interval of the robot's process. Why: a worker thread preparing a trajectory
#: in Python would otherwise hold the GIL for up to 5 ms (the default) each time the control
#: thread wants it back, halving the 500 Hz loop
GIL_SWITCH_INTERVAL_S = 0.0005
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


def _verb_wait(verb: str) -> float:
    """How long a verb's server side waits for the control thread (see :data:`VERB_MARGIN_S`)."""
    return max(0.2, min(COMMAND_TIMEOUT, timeout(verb) - VERB_MARGIN_S))


def _verb_wait_long(verb: str) -> float:
    """The same for verbs that wait for long work (no :data:`COMMAND_TIMEOUT` cap)."""
    return max(0.2, timeout(verb) - VERB_MARGIN_S)


class _Command:
    """A function for the control thread, with a deadline: pending → running | cancelled."""

    __slots__ = ("deadline", "fn", "fut", "lock", "state")

    def __init__(self, fn: Callable[[], Any], deadline: float) -> None:
        self.fn = fn
        self.fut: Future[Any] = Future()
        self.deadline = deadline
        self.lock = threading.Lock()
        self.state = "pending"


@dataclass
class _Job:
    """One execution request on its way through the worker thread to the control thread.

    ``state``: pending → preparing → started | refused | cancelled; ``cancelled`` is final
    (set by the waiting verb at its deadline, or by e-stop / stop) and the control thread never
    starts a cancelled or expired job."""

    t: Any
    pose: Any
    gripper: Any
    commander: str | None
    execution_id: str | None
    retime: bool
    skill: str | None
    deadline: float
    start_within: float = EXECUTE_DEADLINE_S  # s from arrival to the deadline (for the reason)
    checked_at: float = 0.0  # when the commander was found alive
    state: str = "pending"
    why: str = ""
    execution: str | None = None
    duration: float = 0.0
    rejection: Rejection | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    done: threading.Event = field(default_factory=threading.Event)

    def cancel(self, why: str) -> bool:
        """Cancel unless it started already; True when it is (now) cancelled."""
        with self.lock:
            if self.state in ("pending", "preparing"):
                self.state, self.why = "cancelled", why
            return self.state == "cancelled"

    def dead(self) -> bool:
        return self.state == "cancelled" or time.monotonic() > self.deadline


class _TeachAborted(Exception):
    """An e-stop during a teaching run: the run stops at once."""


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
        isolate_preparation: bool = True,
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
        self._commands: queue.Queue[_Command] = queue.Queue()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._snapshot: dict[str, np.ndarray] = self.world.object_poses()
        self._last_state_t = -1.0
        self._latest_state: RobotState | None = None  # what robot/state answers a query with
        self._episode: dict[str, Any] | None = None  # the open episode (demonstration or execution)
        self._exec_episode: dict[str, str] = {}
        self._announced: set[str] = set()  # execution episodes whose EpisodeStarted is out
        self._alive: set[str] = set()
        self._gone_at: dict[str, float] = {}  # monotonic time each service's token last went
        self._jobs: queue.Queue[_Job] = queue.Queue()
        self._active_jobs: set[int] = set()
        self._job_list: dict[int, _Job] = {}
        self._jobs_lock = threading.Lock()
        self._kinematics = self.driver.kinematics()  # the worker's own (thread-safe) copy
        #: the process that prepares executions (``isolate_preparation``); else the worker does
        self._preparer = Preparer(timestep) if isolate_preparation else None
        #: what the control thread does that keeps it from stepping (a layout), or None
        self.long_job: str | None = None
        #: the request the worker thread is preparing now, or None
        self.preparing: _Job | None = None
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
        bus.queryable(k.robot_state, Empty, self._h_state)  # the latest state, for a one-shot get
        if self.simulated:
            bus.queryable(k.robot_sim_layout, SimLayoutRequest, self._h_sim_layout)
        bus.subscribe(k.robot_target, TargetPose, self._on_target, queue_size=100)
        bus.watch_alive(None, self._on_alive)
        self._thread = threading.Thread(target=self._loop, name="robot-control", daemon=True)
        self._worker = threading.Thread(target=self._prepare_loop, name="robot-prepare", daemon=True)

    # -- lifetime ------------------------------------------------------------------------------
    def start(self) -> RobotService:
        if sys.getswitchinterval() > GIL_SWITCH_INTERVAL_S:
            sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        if self._preparer is not None:
            self._preparer.start()
        self._worker.start()
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        for th in (self._thread, self._worker):
            if th.is_alive():
                th.join(timeout=10.0)
        if self._preparer is not None:
            self._preparer.close()

    def __enter__(self) -> RobotService:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the control thread --------------------------------------------------------------------
    def _call(self, fn: Callable[[], Any], timeout: float = COMMAND_TIMEOUT) -> Any:
        """Run ``fn`` in the control thread at its next cycle and return its result (or raise).

        Not taken within ``timeout``: dropped (it never runs later) and :class:`TimeoutError`."""
        if threading.current_thread() is self._thread:
            return fn()
        cmd = _Command(fn, time.monotonic() + timeout)
        self._commands.put(cmd)
        try:
            return cmd.fut.result(timeout=timeout)
        except FutureTimeout:
            with cmd.lock:
                if cmd.state == "pending":
                    cmd.state = "cancelled"
                    busy = f" (busy: {self.long_job})" if self.long_job else ""
                    raise TimeoutError(
                        f"the robot's control thread did not take the command within {timeout:.1f} s"
                        f"{busy}; it was dropped and will not run"
                    ) from None
            return cmd.fut.result(timeout=LAYOUT_TIMEOUT)  # running now: its result

    def _post(self, fn: Callable[[], Any]) -> None:
        """Queue ``fn`` for the control thread without waiting; it is never dropped."""
        self._commands.put(_Command(fn, float("inf")))

    def _run_commands(self) -> None:
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return
            with cmd.lock:
                if cmd.state != "pending":
                    continue
                if time.monotonic() > cmd.deadline:
                    cmd.state = "cancelled"
                    cmd.fut.set_exception(
                        TimeoutError("the command expired before the control thread took it")
                    )
                    continue
                cmd.state = "running"
            try:
                cmd.fut.set_result(cmd.fn())
            except Exception as exc:  # noqa: BLE001 - the caller gets the error
                cmd.fut.set_exception(exc)

    @contextlib.contextmanager
    def _long(self, what: str) -> Iterator[None]:
        """Mark a stretch of the control thread that does not step the robot (e-stop then
        answers at once, and is applied at the next step)."""
        self.long_job = what
        try:
            yield
        finally:
            self.long_job = None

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
        if self.teach_running and robot.mode == "estop" and threading.current_thread() is self._thread:
            raise _TeachAborted("e-stop")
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
    def _announced_episode(self, execution_id: str) -> str | None:
        """The running execution's episode, once its ``EpisodeStarted`` has been emitted."""
        ep = self._exec_episode.get(execution_id)
        return ep if ep in self._announced else None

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
            episode_id=self._episode["id"] if self._episode else self._announced_episode(ex.id if ex else ""),
        )
        self.bus.publish(self.bus.keys.robot_state, msg, drop_if_congested=True)
        self._latest_state = msg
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
            self._announced.discard(ep or "")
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
        if self.robot.mode == "estop" or self.robot.estop_pending:
            return Reply(ok=False, error="e-stop is active; reset it first (skillweave robot mode hold)")

        def do() -> dict[str, np.ndarray]:
            if self.robot.mode in ("executing", "streaming") or self.robot.recorder is not None:
                raise RobotError("the arm is moving or a demonstration runs; lay out the scene after it")
            with self._long("sim_layout"):
                poses = lay_out(self.world, self.robot, req.layout, np.random.default_rng(req.seed))
            self.robot.impedance.posture = self.world.q().copy()
            with self._lock:
                self._snapshot = self.world.object_poses()
            self.bus.emit(self.truth_event("layout"))
            return poses

        try:
            poses = self._call(do, timeout=min(LAYOUT_TIMEOUT, _verb_wait_long("robot.sim_layout")))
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

    def _refreshed_poses(self) -> dict[str, np.ndarray]:
        self._refresh_for_capture()
        return self.world.object_poses()

    def _perception_scene(
        self, truth: dict[str, np.ndarray], wait: float
    ) -> tuple[dict[str, np.ndarray], Scene] | None:
        """Perception's scene (declared objects from the simulator's ``truth``), or None; any
        thread but the control thread (it waits up to ``wait`` s)."""
        time.sleep(STATE_REACHES_PERCEPTION)  # the refreshed state reaches perception's subscriber
        try:
            reply = self.bus.get(
                self.bus.keys.perception_capture,
                CaptureRequest(),
                SceneReply,
                timeout=max(0.1, min(timeout("perception.capture"), wait)),
            )
        except BusError as exc:
            log.info("no scene from perception (%s); using the simulator's ground truth", exc)
            return None
        if reply.scene is None or not reply.scene.objects:
            return None
        poses: dict[str, np.ndarray] = {o.object_class: np.asarray(o.pose) for o in reply.scene.objects}
        # declared objects: the simulator knows where it put them
        for name, pose in truth.items():
            if not catalogue.get(name).detectable:
                poses[name] = pose
        return poses, reply.scene

    def capture_scene(self, wait: float | None = None) -> tuple[dict[str, np.ndarray], Scene, str]:
        """Object poses at a demonstration's start: perception if it answers, else ground truth.

        In the control thread the robot keeps stepping (holding, e-stop applied) while another
        thread waits for perception; from any other thread the refresh is handed to the control
        thread and the wait happens here."""
        wait = timeout("perception.capture") if wait is None else wait
        if threading.current_thread() is self._thread:
            self._refresh_for_capture()
            truth = self.world.object_poses()
        else:
            truth = self._call(self._refreshed_poses)
        if self.use_perception:
            if threading.current_thread() is self._thread:
                fut: Future[Any] = Future()

                def ask() -> None:
                    try:
                        fut.set_result(self._perception_scene(truth, wait))
                    except Exception as exc:  # noqa: BLE001
                        fut.set_exception(exc)

                threading.Thread(target=ask, name="robot-capture", daemon=True).start()
                while not fut.done():
                    self.robot.step()  # holds the arm; commands, state, e-stop go on
                got = fut.result()
            else:
                got = self._perception_scene(truth, wait)
            if got is not None:
                return got[0], got[1], "perception"
        return truth, scene_from_poses(truth), "ground_truth"

    def _begin_episode(
        self, task: str, wait: float | None = None
    ) -> tuple[str, dict[str, np.ndarray], Scene, str]:
        poses, scene, source_name = self.capture_scene(wait)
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

    def _finish_episode(self, demo: RecordedDemonstration | None, outcome: Any, reason: str = "") -> None:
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
                if self.robot.mode == "estop" or self.robot.estop_pending:
                    break
                # a new scene (the arm is reset to home); the index lets a teacher alternate sides
                with self._long("laying out a teaching scene"):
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
                except _TeachAborted:
                    raise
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
        except (_TeachAborted, RobotError) as exc:
            log.warning("teaching run stopped: %s", exc)
            self.robot.recorder = None
            self.driver.clear_hand_wrench()
            self._finish_episode(None, "aborted", f"teaching stopped: {exc}")
        finally:
            self.teach_running = False
            self.robot.on_cycle = self._on_cycle

    # -- verbs -----------------------------------------------------------------------------------
    def _h_mode(self, req: ModeRequest) -> Reply:
        estops = self.robot.estop_requested  # an e-stop sent after this request wins

        def do() -> None:
            if self.robot.estop_requested != estops:
                raise RobotError("an e-stop arrived while this request waited; send it again to release")
            if req.mode in ("hold", "idle") and self.robot.mode == "estop":
                self.robot.reset_estop()
            else:
                self.robot.set_mode("hold" if req.mode == "idle" else req.mode)

        self._call(do, _verb_wait("robot.mode"))
        return Reply()

    def _h_gripper(self, req: GripperRequest) -> Reply:
        self._call(
            lambda: self.robot.set_gripper(1.0 if req.action == "open" else 0.0), _verb_wait("robot.gripper")
        )
        return Reply()

    def _cancel_jobs(self, why: str) -> None:
        with self._jobs_lock:
            jobs = list(self._job_list.values())
        for job in jobs:
            job.cancel(why)

    def _flag_and_wait(self, kind: str, seq: int) -> None:
        """Answer once the control loop applied the flag (or at once while it is in a long job)."""
        self.robot.wait_applied(kind, seq, ESTOP_ACK_WAIT_S, give_up=lambda: self.long_job is not None)

    def _h_stop(self, req: StopRequest) -> Reply:
        seq = self.robot.request_stop()
        self._cancel_jobs("stopped")
        self._flag_and_wait("stop", seq)
        return Reply()

    def _h_estop(self, req: StopRequest) -> Reply:
        seq = self.robot.request_estop(req.source)
        self._cancel_jobs("e-stop")
        self._flag_and_wait("estop", seq)
        return Reply()

    # -- executions: checked in the worker thread, started by the control thread -----------------
    def _commander_alive(self, name: str, until: float) -> bool:
        if name in self._alive:
            return True
        wait = min(COMMANDER_QUERY_S, until - time.monotonic())
        if wait <= 0:
            return False
        try:
            replies = self.bus.session.liveliness().get(self.bus.keys.alive(name), timeout=wait)
            return any(r.ok is not None for r in replies)
        except Exception:  # noqa: BLE001 - a closing session: not alive
            return False

    def _refused(self, job: _Job | None, execution_id: str | None, rejection: Rejection) -> ExecuteReply:
        try:
            self.bus.emit(ExecutionRejectedEvent(execution_id=execution_id or "", reasons=[str(rejection)]))
        except Exception:  # noqa: BLE001 - the caller gets the reply whatever happens
            log.exception("could not publish the rejection")
        return ExecuteReply(
            ok=False, error=str(rejection), execution_id=execution_id, reasons=[str(rejection)]
        )

    def _submit(self, job: _Job) -> ExecuteReply | None:
        """Queue ``job`` for the worker and wait for it until its deadline; an error reply, or
        None once it started."""
        with self._jobs_lock:
            self._job_list[id(job)] = job
        try:
            self._jobs.put(job)
            job.done.wait(max(0.0, job.deadline - time.monotonic()))
            if not job.done.is_set():
                job.cancel(f"not started within {job.start_within:.1f} s of its arrival")
                job.done.wait(0.2)  # a start in progress finishes (the caller waits 1 s more)
            with job.lock:
                state = job.state
                if state in ("pending", "preparing"):  # still running: it will never start now
                    job.state = state = "cancelled"
                    job.why = job.why or f"not started within {job.start_within:.1f} s of its arrival"
            if state == "started":
                return None
            if state == "cancelled":
                return self._refused(
                    job, job.execution_id, Rejection("expired", f"{job.why}; it will not run")
                )
            return self._refused(job, job.execution_id, job.rejection or Rejection("refused", job.why))
        finally:
            with self._jobs_lock:
                self._job_list.pop(id(job), None)

    def _prepare_loop(self) -> None:
        """The worker thread: prepares one request at a time, then hands it to the control thread."""
        while not self._stop.is_set():
            try:
                job = self._jobs.get(timeout=0.2)
            except queue.Empty:
                continue
            self.preparing = job
            try:
                self._prepare(job)
            except Exception as exc:  # noqa: BLE001 - never lose the worker
                log.exception("preparing execution %s failed", job.execution_id)
                with job.lock:
                    if job.state in ("pending", "preparing"):
                        job.state, job.rejection = (
                            "refused",
                            Rejection("error", f"{type(exc).__name__}: {exc}"),
                        )
            finally:
                self.preparing = None
                job.done.set()

    def _prepare_job(self, job: _Job, start: Any) -> PreparedExecution:
        """Prepare ``job`` from the arm state ``start``: in the preparer process (never slowing
        the control loop), or in this thread when the service runs without one or it is not
        ready (starting up, or restarting after a cancelled request)."""
        if self._preparer is not None and self._preparer.ready:
            try:
                traj, sampler = self._preparer.prepare(
                    {
                        "t": np.asarray(job.t, float),
                        "pose": np.asarray(job.pose, float),
                        "gripper": np.asarray(job.gripper, float),
                        "skill": bool(job.skill) and self._timeable(job),
                        "retime": bool(job.retime),
                        "q": np.asarray(start.q, float),
                        "ee": np.asarray(start.ee_pose, float),
                    },
                    job.dead,
                )
            except PrepareRefused as exc:
                raise ExecutionRejected(exc.rejection) from None
            return PreparedExecution(
                id=job.execution_id or uuid.uuid4().hex[:12],
                trajectory=traj,
                sampler=sampler,
                commander=job.commander,
                q_start=np.asarray(start.q, float).copy(),
                ee_start=np.asarray(start.ee_pose, float).copy(),
            )
        t, pose, gripper = self._timed_for_execution(job, cancelled=job.dead)
        return self.robot.prepare(
            t,
            pose,
            gripper,
            commander=job.commander,
            execution_id=job.execution_id,
            retime=job.retime,
            start=start,
            kinematics=self._kinematics,
            cancelled=job.dead,
            check_size=False,
        )

    def _prepare(self, job: _Job) -> None:
        with job.lock:
            if job.state != "pending" or job.dead():
                job.state = "cancelled"
                job.why = job.why or "its deadline passed while it waited to be prepared"
                return
            job.state = "preparing"
        try:
            for attempt in range(2):
                start = self.robot.state  # the latest step's reading (never mutated afterwards)
                prep = self._prepare_job(job, start)
                try:
                    swap = functools.partial(self._swap, job, prep)
                    self._call(swap, timeout=max(0.05, job.deadline - time.monotonic()))
                    return
                except ExecutionRejected as exc:
                    if exc.rejection.code != "moved" or attempt == 1:
                        raise
                    log.info("execution %s: %s; checking again", job.execution_id, exc.rejection.reason)
        except ExecutionRejected as exc:
            with job.lock:
                if job.state == "preparing":
                    job.state, job.rejection = "refused", exc.rejection
        except (Cancelled, TimeoutError):
            with job.lock:
                if job.state == "preparing":
                    job.state = "cancelled"
                    job.why = job.why or f"not started within {job.start_within:.1f} s of its arrival"

    def _swap(self, job: _Job, prep: PreparedExecution) -> str:
        """Control thread: start the prepared execution unless its request is dead."""
        with job.lock:
            if job.state != "preparing" or time.monotonic() > job.deadline:
                if job.state == "preparing":
                    job.state = "cancelled"
                    job.why = f"not started within {job.start_within:.1f} s of its arrival"
                raise Cancelled(job.why)
            c = job.commander
            if c is not None and c not in self._alive and self._gone_at.get(c, -1.0) >= job.checked_at:
                raise ExecutionRejected(Rejection("commander", f"commander {c!r} left the bus"))
            ex_id = self.robot.start_prepared(prep)
            job.state, job.execution = "started", ex_id
            job.duration = prep.sampler.duration
            return ex_id

    def _h_execute(self, req: ExecuteRequest) -> Reply:
        arrived = time.monotonic()
        tr = req.trajectory
        too_big = check_request_size(tr.t, tr.pose, tr.gripper, tr.position_cov)
        if too_big is not None:
            return self._refused(None, req.execution_id, too_big)
        wait = start_within(req.reply_timeout)
        job = _Job(
            t=tr.t,
            pose=tr.pose,
            gripper=tr.gripper,
            commander=req.commander,
            execution_id=req.execution_id,
            retime=req.retime,
            skill=req.skill,
            deadline=arrived + wait,
            start_within=wait,
        )
        if not req.commander:
            return self._refused(
                job,
                req.execution_id,
                Rejection("commander", "a motion needs a commander: the caller's own bus service name"),
            )
        if not self._commander_alive(req.commander, job.deadline):
            return self._refused(
                job,
                req.execution_id,
                Rejection(
                    "commander",
                    f"commander {req.commander!r} holds no liveliness token on the bus; a motion "
                    "needs a live commander (pass your own bus service name)",
                ),
            )
        job.checked_at = time.monotonic()
        try:
            self.robot._refuse_busy()
        except ExecutionRejected as exc:
            return self._refused(job, req.execution_id, exc.rejection)
        failed = self._submit(job)
        if failed is not None:
            return failed
        ex_id = str(job.execution)
        self.bus.emit(
            ExecutionStarted(execution_id=ex_id, skill=req.skill, duration=job.duration, n_points=len(tr.t))
        )
        if req.episode:
            ep = f"exec_{ex_id}"
            self._exec_episode[ex_id] = ep  # before the emit: an end in between still closes it
            self.bus.emit(
                EpisodeStarted(
                    episode_id=ep,
                    kind="execution",
                    skill=req.skill,
                    scene=scene_from_poses(self.world.object_poses()),
                    scene_source="ground_truth",
                )
            )
            # states name the episode only once its start is out (a recorder restarted now
            # resumes it; one that sees a state first would otherwise guess)
            self._announced.add(ep)
        return ExecuteReply(execution_id=ex_id)

    @staticmethod
    def _timeable(req: Any) -> bool:
        """Whether a request's arrays are sane enough to be timed (else the checks say why)."""
        tr = getattr(req, "trajectory", req)
        t = np.asarray(tr.t, float)
        poses = np.asarray(tr.pose, float)
        gripper = np.asarray(tr.gripper, float)
        if check_request_size(t, poses, gripper) is not None:
            return False  # refused by the limits, not timed
        with np.errstate(all="ignore"):
            return (
                t.ndim == 1
                and len(t) >= 3
                and poses.shape == (len(t), 7)
                and gripper.shape == (len(t),)
                and bool(np.all(np.isfinite(poses)))
                and bool(np.all(np.isfinite(t)))
                and bool(np.all(np.diff(t) > 0))
                and bool(np.all(np.abs(poses[:, :3]) <= MAX_COORDINATE))
                and bool(
                    np.all(np.abs(np.linalg.norm(poses[:, 3:], axis=1) - 1.0) <= QUATERNION_NORM_TOLERANCE)
                )
            )

    @classmethod
    def _timed_for_execution(
        cls, req: Any, cancelled: Callable[[], bool] | None = None
    ) -> tuple[Any, Any, Any]:
        """A skill's prediction brought to rest and slowed to the limits
        (:func:`services.robot.timing.prepare_execution`) instead of being refused for the
        demonstrations' pace; anything else (no skill named, or too malformed to time: the
        checks then say why) as sent. ``req`` has ``t``, ``pose``, ``gripper`` and ``skill``
        (a job) or a ``trajectory`` (an :class:`ExecuteRequest`)."""
        tr = getattr(req, "trajectory", req)
        if req.skill and cls._timeable(req):
            t = np.asarray(tr.t, float)
            before = float(t[-1] - t[0])
            t, poses, gripper = prepare_execution(
                t, np.asarray(tr.pose, float), np.asarray(tr.gripper, float), cancelled=cancelled
            )
            log.info(
                "prediction of %s timed for the limits: %.1f s -> %.1f s", req.skill, before, float(t[-1])
            )
            return t, poses, gripper
        return tr.t, tr.pose, tr.gripper

    def _h_home(self, _req: Empty) -> Reply:
        home = home_pose()
        s = self.robot.state
        dist = float(np.linalg.norm(s.ee_pose[:3] - home[:3]))
        ang = float(quat_angle(s.ee_pose[3:], home[3:]))
        if dist > HOME_UNSUPERVISED_M or ang > HOME_UNSUPERVISED_RAD:
            rej = Rejection(
                "commander",
                f"the arm is {dist:.2f} m and {np.degrees(ang):.0f}° from home: robot/home moves without "
                f"a commander only within {HOME_UNSUPERVISED_M} m and "
                f"{np.degrees(HOME_UNSUPERVISED_RAD):.0f}°; `skillweave robot home` sends a supervised "
                "execution",
            )
            return ExecuteReply(ok=False, error=str(rej), reasons=[str(rej)])
        job = _Job(
            t=np.array([0.0, 0.5]),
            pose=np.stack([home, home]),
            gripper=np.ones(2),
            commander=None,
            execution_id=None,
            retime=False,
            skill=None,
            deadline=time.monotonic() + min(EXECUTE_DEADLINE_S, _verb_wait_long("robot.home")),
        )
        try:
            self.robot._refuse_busy()
        except ExecutionRejected as exc:
            return ExecuteReply(ok=False, error=str(exc.rejection), reasons=[str(exc.rejection)])
        failed = self._submit(job)
        if failed is not None:
            return failed
        return ExecuteReply(execution_id=job.execution)

    def _h_teach(self, req: TeachRequest) -> Reply:
        if req.verb == "run":
            if req.task not in TASKS:
                return Reply(ok=False, error=f"unknown teaching task {req.task!r}; known: {', '.join(TASKS)}")
            missing = [n for n in TASK_OBJECTS[req.task] if n not in self.world.object_names]
            if missing:
                return Reply(ok=False, error=f"task {req.task} needs {missing} in the simulated world")
            if self.teach_running or self.robot.recorder is not None:
                return Reply(ok=False, error="a demonstration is already running")
            if self.robot.mode == "estop" or self.robot.estop_pending:
                return Reply(ok=False, error="e-stop is active; reset it first (skillweave robot mode hold)")
            self.teach_jobs.put(req)
            return Reply()
        wait = _verb_wait("robot.teach")
        if req.verb == "start":
            # the scene is captured here, not in the control thread (perception may take 10 s)
            r = self.robot
            if req.task is None:
                raise RobotError("teach start needs a task name")
            if r.recorder is not None:
                raise RobotError(f"demonstration {r.recorder.demo_id} is already recording")
            if r.mode == "estop" or r.estop_pending or self.teach_running or r._execution is not None:
                raise RobotError(f"cannot start a demonstration now (mode {r.mode})")
            if self._episode is not None:
                raise RobotError("a demonstration is being started")
            t_end = time.monotonic() + wait
            task = req.task
            _, poses, _, source = self._begin_episode(task, wait=max(0.1, wait - 1.0))

            def start() -> None:
                if r.recorder is not None or self.teach_running or r._execution is not None:
                    raise RobotError(f"cannot start a demonstration now (mode {r.mode})")
                r.start_demonstration(task, poses, source == "ground_truth")

            try:
                self._call(start, max(0.1, t_end - time.monotonic()))
            except (RobotError, TimeoutError) as exc:
                self._finish_episode(None, "failed", str(exc))
                raise
            return Reply()

        def do() -> None:
            r = self.robot
            if req.verb in ("pause", "resume"):
                r.pause_demonstration(req.verb == "pause")
            elif req.verb in ("stop", "cancel"):
                demo = r.stop_demonstration(cancel=req.verb == "cancel")
                self._finish_episode(demo, "completed" if demo is not None else "cancelled")
            elif req.verb == "gripper_open":
                r.set_gripper(1.0)
            elif req.verb == "gripper_close":
                r.set_gripper(0.0)

        self._call(do, wait)
        return Reply()

    def _on_target(self, msg: TargetPose) -> None:
        """A streamed target: handed to the control thread without waiting (a stream has no reply);
        refused unless its commander holds a liveliness token."""
        if not msg.commander or msg.commander not in self._alive:
            self._warn_target(
                f"streamed target refused: commander {msg.commander!r} holds no liveliness token"
            )
            return

        def do() -> None:
            if msg.commander not in self._alive:  # gone while the target waited
                self._warn_target(f"streamed target refused: commander {msg.commander!r} left the bus")
                return
            try:
                self.robot.stream_target(msg.pose, msg.gripper, commander=msg.commander)
            except RobotError as exc:
                self._warn_target(f"streamed target refused: {exc}")

        self._post(do)

    _last_target_warning = 0.0

    def _warn_target(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last_target_warning > 1.0:  # a 100 Hz stream would flood the log
            self._last_target_warning = now
            log.warning(text)

    def _h_state(self, _req: Empty) -> Reply:
        """The state last published on robot/state: a tool that asks once (``z_get``) need not
        subscribe and wait for the stream."""
        state = self._latest_state
        if state is None:
            return StateReply(ok=False, error="no state published yet")
        return StateReply(state=state)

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
        self._gone_at[service] = time.monotonic()
        self._alive.discard(service)

        def lost() -> None:
            if self.robot.commander_lost(service):
                log.warning("commander %s disappeared: holding", service)

        self._post(lost)  # never dropped: an execution must not outlive its commander
