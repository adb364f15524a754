"""The robot node on the bus: the arm's control loop, state stream, verbs and events.

Thin on purpose — the behaviour is :class:`services.robot.arm.Robot` (modes, safety, execution,
e-stop); this module moves messages, with executions in :mod:`services.robot.execution` and
demonstrations in :mod:`services.robot.teaching` (mixins, split along those seams). The arm
comes from a :class:`~services.robot.backend.RobotBackend` chosen by configuration
(``--driver sim``, the default: the simulation package's ``robot_backend``, which also brings the
simulation-only verbs and the simulated teacher); this package imports no simulator.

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
- The scene a demonstration starts from comes with its request (the caller captured it): the
  robot never waits for perception.

**Commanders.** A motion (``robot/execute``, ``robot/target``) must name as ``commander`` a
service whose liveliness token is on the bus (callers pass their own ``Bus`` service name);
``""`` or a name nobody holds is refused, so every motion has someone the robot watches.
``robot/home`` carries no commander: it is accepted unsupervised only as a short move (within
:data:`HOME_UNSUPERVISED_M` and :data:`HOME_UNSUPERVISED_RAD` of home, at most ~3 s at the
0.1 m/s approach); ``skillweave robot home`` sends a supervised execution instead.

Bus (keys from :mod:`shared.keys`):

- publishes ``robot/state`` (100 Hz), ``robot/progress`` (:class:`ExecutionProgress`), events
  ``EpisodeStarted``/``EpisodeStopped`` around each demonstration and execution,
  ``DemonstrationRecorded`` (t, pose (N, 7), gripper (N), q and the scene at the start: the
  skill engine derives the task frames from it when it trains, :mod:`services.skills.scene_frames`),
  ``ExecutionStarted``/``Finished``/``Aborted``/``Rejected``, ``EStopTriggered``;
- queryables ``robot/mode`` (:class:`ModeRequest`; ``hold`` also releases an e-stop),
  ``robot/gripper``, ``robot/execute`` (:class:`ExecuteRequest` → :class:`ExecuteReply` with the
  rejection reasons), ``robot/stop``, ``robot/estop``, ``robot/teach`` (:class:`TeachRequest`:
  ``run`` a simulated teacher for N demonstrations, or ``start``/``pause``/``resume``/``stop``/
  ``cancel``/``gripper_open``/``gripper_close`` for a hand-guided one), ``robot/guide``
  (:class:`GuideRequest`: a person's push in teaching mode, :mod:`services.robot.guiding`), ``robot/home`` and
  ``robot/state`` (the latest state, for a one-shot get);
- simulation only (registered by the simulation backend): ``robot/sim_scene`` (ground truth,
  answered from a snapshot), ``robot/sim_layout`` and :class:`GroundTruthScene` events (see
  the simulation package's ``robot_backend``);
- subscribes ``robot/target`` (:class:`TargetPose`, streamed targets within 5 cm of the hand):
  tracked in mode ``streaming``; when none arrives for 0.2 s of simulated time the robot holds;
- watches every liveliness token: when the process that commanded the current execution
  disappears, the robot aborts and holds.

The scene at the start of a demonstration is handed in by the caller (``TeachRequest.scene``:
the teaching client captured it from perception, :mod:`services.robot.teach_client`), else it is
the backend's true object poses, flagged ``ground_truth`` (:mod:`services.robot.teaching`); the
robot asks perception for nothing.

An execution request that names a skill (a predicted trajectory) is brought to rest and slowed
to the limits (:func:`services.robot.timing.prepare_execution`) before the safety checks; a
bare trajectory (``skillweave robot execute FILE``) is checked as sent.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any

from services.robot.arm import RecordedDemonstration, Robot, RobotError
from services.robot.backend import DEFAULT_BACKEND, RobotBackend, load_backend
from services.robot.execution import (
    COMMAND_TIMEOUT,
    ESTOP_ACK_WAIT_S,
    EXECUTE_DEADLINE_S,
    HOME_UNSUPERVISED_M,
    HOME_UNSUPERVISED_RAD,
    ExecutionMixin,
    _Job,
    start_within,
    verb_wait,
    verb_wait_long,
)
from services.robot.guiding import Guiding
from services.robot.preparer import Preparer
from services.robot.publishing import PublishingMixin
from services.robot.teaching import TeachAborted, TeachingMixin, scene_from_poses
from shared.bus import Bus
from shared.messages import (
    DemonstrationRecorded,
    Empty,
    EpisodeStopped,
    ExecuteRequest,
    GripperRequest,
    GuideRequest,
    ModeRequest,
    Reply,
    RobotState,
    StateReply,
    StopRequest,
    TargetPose,
    TeachRequest,
)

__all__ = [
    "EXECUTE_DEADLINE_S",
    "HOME_UNSUPERVISED_M",
    "HOME_UNSUPERVISED_RAD",
    "RobotService",
    "scene_from_poses",
    "start_within",
    "verb_wait",
    "verb_wait_long",
]

log = logging.getLogger("skillweave.robot")

STATE_PERIOD = 0.01  # s simulated between RobotState messages (100 Hz)
#: s a caller whose command started just as it gave up waits for its result (a layout's IK)
RUNNING_COMMAND_WAIT_S = 20.0
#: s: the GIL switch interval of the robot's process. Why: a worker thread preparing a trajectory
#: in Python would otherwise hold the GIL for up to 5 ms (the default) each time the control
#: thread wants it back, halving the 500 Hz loop
GIL_SWITCH_INTERVAL_S = 0.0005


class _Command:
    """A function for the control thread, with a deadline: pending → running | cancelled."""

    __slots__ = ("deadline", "fn", "fut", "lock", "state")

    def __init__(self, fn: Callable[[], Any], deadline: float) -> None:
        self.fn = fn
        self.fut: Future[Any] = Future()
        self.deadline = deadline
        self.lock = threading.Lock()
        self.state = "pending"


class RobotService(ExecutionMixin, TeachingMixin, PublishingMixin):
    """The arm on the bus; see the module docstring."""

    log = log

    def __init__(
        self,
        bus: Bus,
        backend: RobotBackend | None = None,
        *,
        speed: float = 1.0,
        isolate_preparation: bool = True,
        driver: str = DEFAULT_BACKEND,
        **backend_options: Any,
    ) -> None:
        """``backend`` drives the arm; without one, the backend named ``driver`` is built with
        ``backend_options`` (for the simulation: ``objects``, ``timestep``, ``scene_seed``)."""
        self.bus = bus
        self.speed = speed
        self.backend: RobotBackend = (
            backend if backend is not None else load_backend(driver, **backend_options)
        )
        self.driver = self.backend.driver
        self.robot = Robot(self.driver)
        self._commands: queue.Queue[_Command] = queue.Queue()
        self._stop = threading.Event()
        self._lock = threading.Lock()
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
        self._preparer = (
            Preparer(self.driver.dt, self.backend.kinematics_factory) if isolate_preparation else None
        )
        #: what the control thread does that keeps it from stepping (a layout), or None
        self.long_job: str | None = None
        #: the request the worker thread is preparing now, or None
        self.preparing: _Job | None = None
        self.states_published = 0
        self.teach_jobs: queue.Queue[TeachRequest] = queue.Queue()
        self.teach_running = False
        self.robot.on_cycle = self.on_cycle
        #: the hand of ``robot/guide`` (services.robot.guiding)
        self.guiding = Guiding(self)
        self._wall0 = time.monotonic()
        self._sim0 = self.driver.time
        k = bus.keys
        bus.queryable(k.robot_mode, ModeRequest, self._h_mode)
        bus.queryable(k.robot_gripper, GripperRequest, self._h_gripper)
        bus.queryable(k.robot_execute, ExecuteRequest, self._h_execute)
        bus.queryable(k.robot_stop, StopRequest, self._h_stop)
        bus.queryable(k.robot_estop, StopRequest, self._h_estop)
        bus.queryable(k.robot_teach, TeachRequest, self._h_teach)
        bus.queryable(k.robot_guide, GuideRequest, self.guiding.handle)
        bus.queryable(k.robot_home, Empty, self._h_home)
        bus.queryable(k.robot_state, Empty, self._h_state)  # the latest state, for a one-shot get
        self.backend.attach(self)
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
        self.backend.close()

    def __enter__(self) -> RobotService:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the control thread --------------------------------------------------------------------
    def call(self, fn: Callable[[], Any], timeout: float = COMMAND_TIMEOUT) -> Any:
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
            return cmd.fut.result(timeout=RUNNING_COMMAND_WAIT_S)  # running now: its result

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
    def long(self, what: str) -> Iterator[None]:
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

    def on_cycle(self, robot: Robot) -> None:
        """Called by the robot every control cycle (also inside teaching runs)."""
        if self.teach_running and robot.mode == "estop" and threading.current_thread() is self._thread:
            raise TeachAborted("e-stop")
        self._run_commands()
        self.guiding.on_cycle()  # after the commands and the e-stop, before the physics step
        if self.driver.time - self._last_state_t >= STATE_PERIOD - 1e-9:
            self._last_state_t = self.driver.time
            self._publish_state()
        self._drain_events()
        self.backend.on_cycle()
        self._pace()

    def _loop(self) -> None:
        log.info("robot control loop running (%.0f Hz, speed %s)", 1.0 / self.driver.dt, self.speed or "max")
        while not self._stop.is_set():
            try:
                job = self.teach_jobs.get_nowait()
            except queue.Empty:
                job = None
            if job is not None:
                self.backend.run_teach_job(job)
                continue
            self.robot.step()
        self._drain_events()

    # -- demonstrations ------------------------------------------------------------------------
    def finish_episode(self, demo: RecordedDemonstration | None, outcome: Any, reason: str = "") -> None:
        ep = self._episode
        if ep is None:
            return
        if demo is not None:
            # the scene at the start, as the robot was told it; the skill engine turns the task's
            # objects there into its task frames when it trains (services.skills.scene_frames)
            self.bus.emit(
                DemonstrationRecorded(
                    episode_id=ep["id"],
                    task=ep["task"],
                    t=demo.t,
                    pose=demo.poses,
                    gripper=demo.gripper,
                    q=demo.q,
                    scene=ep["scene"],
                    scene_source=ep["source"],
                )
            )
        self.bus.emit(EpisodeStopped(episode_id=ep["id"], outcome=outcome, reason=reason))  # type: ignore[arg-type]
        self._episode = None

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

        self.call(do, verb_wait("robot.mode"))
        return Reply()

    def _h_gripper(self, req: GripperRequest) -> Reply:
        self.call(
            lambda: self.robot.set_gripper(1.0 if req.action == "open" else 0.0), verb_wait("robot.gripper")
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
