"""The agent on the bus: ``skillweave agent`` (queryable ``say``, which ``skillweave say`` and
``chat`` without ``--scene`` ask: one conversation per session, held here).

:class:`BusPort` is the :class:`~.executor.RobotPort` over Zenoh (the agent service's, and the
demo's direct turn's): perception's capture verb
for the scene (and the camera image for a VLM), the skill engine's predict / combine /
compatibility verbs, the robot's execute / stop / mode verbs. Every bus failure becomes a
:class:`~.executor.PortError` with the service's own message, so the conversation reports it
instead of crashing. The service answers ``SayRequest`` with ``SayReply`` and publishes each
line of the conversation as an ``AgentMessage`` and the facts as events.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import signal
import threading
import time
from pathlib import Path
from typing import Any

from shared.cli import wait_until_stopped
from shared.config import AgentConfig
from shared.messages import (
    AgentMessage,
    CaptureRequest,
    CombineRequest,
    CommandReceived,
    CompatRequest,
    DataReply,
    Empty,
    ExecuteReply,
    ExecuteRequest,
    ExecutionAborted,
    ExecutionFinished,
    ExecutionProgress,
    ExecutionRejected,
    ExecutionStarted,
    HiddenTable,
    ModeRequest,
    PredictReply,
    PredictRequest,
    Reply,
    RobotState,
    RoleObject,
    SayReply,
    SayRequest,
    SceneObject,
    SceneReply,
    SchemaGenerated,
    SkillListReply,
    StopRequest,
    ToolCall,
    ToolCallMade,
)
from shared.skill_schema import SchemaError, validate_schema

from .executor import ACCEPTED, EXECUTED, PortError
from .plans import PlanStore, keep_dry_run, run_plan

log = logging.getLogger(__name__)


def _png(rgb: Any) -> bytes | None:
    try:
        import cv2

        ok, buf = cv2.imencode(".png", rgb[..., ::-1])
        return bytes(buf) if ok else None
    except Exception:  # noqa: BLE001 - an image is optional for the planner
        return None


#: Refusal codes of the robot's speed and acceleration limits (``services.robot.safety``): a
#: motion refused only for these runs on the same path slowed down where it was too fast.
DYNAMIC_LIMITS = frozenset({"speed", "angular_speed", "acceleration", "angular_acceleration"})


def too_fast_only(reasons: list[str]) -> bool:
    """Whether every refusal reason (``"code: text"``) is a speed or acceleration limit."""
    return bool(reasons) and all(r.split(":", 1)[0].strip() in DYNAMIC_LIMITS for r in reasons)


class ExecutionWatch:
    """What became of one execution: its outcome event, its progress, the robot's liveliness.

    Subscribes at construction (so it must be made before the request is sent) and keeps
    only what concerns ``execution_id``. :meth:`wait` returns the outcome as a dict with
    ``event``: one of the three outcome events (with their fields), ``"robot gone"`` (the
    robot's token disappeared and no outcome followed within ``GONE_GRACE_S``) or
    ``"timeout"`` (with ``waited_s`` and ``duration_s``).
    """

    #: After the robot's token goes, an outcome already in flight may still arrive.
    GONE_GRACE_S = 0.5

    def __init__(self, bus: Any, execution_id: str, robot_service: str = "robot") -> None:
        self.bus = bus
        self.execution_id = execution_id
        self._cond = threading.Condition()
        self.outcome: dict[str, Any] | None = None
        self.started_duration: float | None = None  # the robot's duration (after its retiming)
        self.fraction = -1.0
        self.advanced_at: float | None = None  # monotonic time the progress last moved on
        self.robot_seen = False
        self.robot_lost_at: float | None = None
        self._subs = [
            bus.subscribe(bus.keys.event(t.TYPE), t, self._on_event)
            for t in (ExecutionStarted, ExecutionFinished, ExecutionAborted, ExecutionRejected)
        ]
        self._subs.append(
            bus.subscribe(bus.keys.robot_progress, ExecutionProgress, self._on_progress, queue_size=10)
        )
        self._alive = bus.session.liveliness().declare_subscriber(
            bus.keys.alive(robot_service), self._on_alive, history=True
        )

    def _on_event(self, ev: Any) -> None:
        if getattr(ev, "execution_id", None) != self.execution_id:
            return
        with self._cond:
            if isinstance(ev, ExecutionStarted):
                self.started_duration = float(ev.duration)
            elif self.outcome is None:
                self.outcome = {"event": ev.TYPE, **ev.model_dump(mode="json")}
            self._cond.notify_all()

    def _on_progress(self, p: ExecutionProgress) -> None:
        if p.execution_id != self.execution_id:
            return
        with self._cond:
            if p.fraction > self.fraction:
                self.fraction = p.fraction
                self.advanced_at = time.monotonic()
                self._cond.notify_all()

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.robot_seen, self.robot_lost_at = True, None
            elif self.robot_seen and self.robot_lost_at is None:
                self.robot_lost_at = time.monotonic()
            self._cond.notify_all()

    def wait(self, planned_s: float, time_scale: float = 1.0, margin_s: float = 30.0) -> dict[str, Any]:
        """Block until the outcome, the robot's loss, or the deadline (see the class docstring)."""
        t0 = time.monotonic()
        with self._cond:
            while True:
                if self.outcome is not None:
                    return self.outcome
                now = time.monotonic()
                if self.robot_lost_at is not None and now - self.robot_lost_at >= self.GONE_GRACE_S:
                    return {"event": "robot gone", "waited_s": now - t0}
                duration = self.started_duration if self.started_duration is not None else planned_s
                deadline = t0 + max(0.0, duration) * time_scale + margin_s
                if self.advanced_at is not None:
                    deadline = max(deadline, self.advanced_at + margin_s)
                if now >= deadline:
                    return {"event": "timeout", "waited_s": now - t0, "duration_s": duration}
                self._cond.wait(min(0.1, deadline - now))

    def close(self) -> None:
        for sub in self._subs:
            sub.close()
        with contextlib.suppress(Exception):  # the session may be closing
            self._alive.undeclare()


class BusPort:
    """The other services, reached over the bus."""

    def __init__(self, bus: Any, wait_margin_s: float = 30.0, time_scale: float = 1.0) -> None:
        from shared.bus import BusError

        self.bus = bus
        self.wait_margin_s = wait_margin_s
        self.time_scale = time_scale  # simulated seconds -> wall seconds (robot speed below real time)
        self.keys = bus.keys
        self._errors = (BusError,)
        self._local = threading.local()  # the last capture's hidden table, per ``say`` thread

    @property
    def hidden(self) -> HiddenTable | None:
        """What of the table the camera could not see in this thread's last capture."""
        return getattr(self._local, "hidden", None)

    def _get(self, key: str, request: Any, reply_type: Any) -> Any:
        try:
            return self.bus.get(key, request, reply_type)
        except self._errors as exc:
            raise PortError(str(exc)) from None

    def capture_scene(self, include_image: bool = False) -> tuple[list[SceneObject], bytes | None]:
        reply = self._get(
            self.keys.perception_capture, CaptureRequest(include_image=include_image), SceneReply
        )
        if reply.scene is None:
            raise PortError("perception answered without a scene")
        image = _png(reply.image.rgb) if include_image and reply.image is not None else None
        self._local.hidden = reply.scene.hidden
        return list(reply.scene.objects), image

    def predict(self, skill: str, objects: list[RoleObject]) -> dict[str, Any]:
        reply = self._get(
            self.keys.skills_predict, PredictRequest(skill=skill, objects=objects), PredictReply
        )
        if reply.trajectory is None:
            raise PortError(f"the skill engine returned no trajectory for {skill}")
        prediction = {"n_points": int(len(reply.trajectory.t)), "trajectory": reply.trajectory}
        made = getattr(self._local, "predictions", None)
        if made is not None:  # a dry run keeps what it predicted (services/agent/plans.py)
            made.append((skill, list(objects), prediction))
        return prediction

    def collect_predictions(self) -> list[tuple[str, list[RoleObject], dict[str, Any]]]:
        """Start keeping this thread's predictions (in order) until :meth:`stop_collecting`."""
        self._local.predictions = []
        return self._local.predictions  # type: ignore[no-any-return]

    def stop_collecting(self) -> None:
        self._local.predictions = None

    def execute(self, skill: str, prediction: dict[str, Any], wait: bool = True) -> dict[str, Any]:
        """Send the trajectory and, with ``wait``, report what really happened to it.

        The robot answers ``robot/execute`` as soon as it has *accepted* the motion; how it
        ends arrives later as an event. So this waits for ``ExecutionFinished`` (success),
        ``ExecutionAborted`` or ``ExecutionRejected`` of this execution id, and gives up when
        the robot's liveliness token goes away mid-motion or when no outcome came within the
        motion's duration (the robot's own figure from ``ExecutionStarted``, else the
        trajectory's) × ``time_scale`` + ``wait_margin_s`` — a deadline that moves on while
        ``robot/progress`` shows the motion advancing (a robot running slower than wall time
        is not cut off). On a timeout the robot is asked to stop. Every failure is a
        :class:`PortError` in words a person understands, with the execution id in ``details``.

        The robot aborts and holds when its commander disappears, so the commander (this
        process) must stay until the outcome; ``wait=False`` is for a commander that stays
        anyway (the agent service) and a caller that follows the events itself.
        """
        from shared.bus import BusError, RemoteError

        traj = prediction["trajectory"]
        slowed: list[str] = []  # why the robot was asked to slow the motion down, if it was
        for retime in (False, True):
            # the prediction's own timing first; refused only for being too fast somewhere (a
            # skill's frames handing over quicker than the arm may move), the same path once
            # more with the robot slowing it down where needed (``ExecuteRequest.retime``)
            req = ExecuteRequest(trajectory=traj, skill=skill, commander=self.bus.service, retime=retime)
            ex_id = req.execution_id
            details: dict[str, Any] = {"execution_id": ex_id}
            watch = ExecutionWatch(self.bus, ex_id)  # listening before the request: no event is missed
            try:
                self.bus.get(self.keys.robot_execute, req, ExecuteReply)
                break
            except RemoteError as exc:
                watch.close()
                reasons = list(getattr(exc.reply, "reasons", None) or []) or [
                    (exc.reply.error if exc.reply is not None else None) or str(exc)
                ]
                if not retime and too_fast_only(reasons):
                    log.info("the robot refused %s as too fast (%s): asking it to slow down", skill, reasons)
                    slowed = reasons
                    continue
                why = "; ".join(reasons)
                if slowed:
                    why += f" (slowed down because first refused as too fast: {'; '.join(slowed)})"
                raise PortError(
                    f"the robot refused {skill}: {why}", {**details, "outcome": "rejected"}
                ) from None
            except BusError as exc:
                watch.close()
                # it may still start (a late acceptance): ask it to stop rather than leave it unwatched
                stopped = self._stop_quietly()
                raise PortError(
                    f"the robot did not accept {skill} ({exc}); "
                    + ("I asked it to stop" if stopped else "and it does not answer a stop either"),
                    {**details, "outcome": "no answer"},
                ) from None
        note = {"slowed_down": "; ".join(slowed)} if slowed else {}
        try:
            if not wait:
                return {"status": ACCEPTED, "execution_id": ex_id, **note}
            planned = float(traj.t[-1] - traj.t[0]) if len(traj.t) else 0.0
            outcome = watch.wait(planned, self.time_scale, self.wait_margin_s)
        finally:
            watch.close()
        kind = outcome["event"]
        if kind == "ExecutionFinished":
            return {
                "status": EXECUTED,
                "execution_id": ex_id,
                **note,
                "duration": outcome.get("duration"),
                "rms_error_mm": outcome.get("rms_error_mm"),
                "max_error_mm": outcome.get("max_error_mm"),
            }
        if kind == "ExecutionAborted":
            raise PortError(
                f"the robot stopped {skill} before the end: {outcome.get('reason') or 'no reason given'}",
                {**details, "outcome": "aborted"},
            )
        if kind == "ExecutionRejected":
            why = "; ".join(outcome.get("reasons") or []) or "no reason given"
            raise PortError(f"the robot refused {skill}: {why}", {**details, "outcome": "rejected"})
        if kind == "robot gone":
            raise PortError(
                f"the robot went offline while doing {skill} (its process stopped answering); "
                "it never reported the motion finished",
                {**details, "outcome": "robot gone"},
            )
        stopped = self._stop_quietly()
        raise PortError(
            f"the robot did not report the end of {skill} within {outcome['waited_s']:.0f} s "
            f"(the motion takes {outcome['duration_s']:.1f} s); "
            + ("I asked it to stop" if stopped else "it does not answer a stop either"),
            {**details, "outcome": "timeout"},
        )

    def _stop_quietly(self) -> bool:
        try:
            self.stop()
        except PortError as exc:
            log.warning("could not stop the robot: %s", exc)
            return False
        return True

    def stop(self) -> dict[str, Any]:
        self._get(
            self.keys.robot_stop, StopRequest(source=self.bus.service, reason="asked in conversation"), Reply
        )
        return {"status": "stopped"}

    def robot_mode(self, timeout: float = 1.0) -> str | None:
        """The robot's current mode from its state stream (None when no state arrives)."""
        got: list[RobotState] = []
        seen = threading.Event()

        def on_state(state: RobotState) -> None:
            got.append(state)
            seen.set()

        sub = self.bus.subscribe(self.keys.robot_state, RobotState, on_state, queue_size=10)
        try:
            seen.wait(timeout)
        finally:
            sub.close()
        return got[-1].mode if got else None

    def start(self) -> dict[str, Any]:
        """Let the robot hold and move again, but never release an emergency stop.

        The robot's ``hold`` mode also resets an e-stop; that must stay a person's deliberate
        act (``skillweave robot mode hold``), not something a chat request can trigger.
        """
        mode = self.robot_mode()
        if mode == "estop":
            raise PortError(
                "the emergency stop is engaged; a person must release it at the robot "
                "(skillweave robot mode hold) before I may move"
            )
        self._get(self.keys.robot_mode, ModeRequest(mode="hold"), Reply)
        return {"status": "holding, ready", "previous_mode": mode}

    def combine(self, sources: list[tuple[str, str]], name: str, schema_yaml: str) -> dict[str, Any]:
        req = CombineRequest(sources=sources, name=name, schema_yaml=schema_yaml)
        reply = self._get(self.keys.skills_combine, req, DataReply)
        out: dict[str, Any] = {
            "status": "combined",
            "name": reply.data.get("name", name),
            "manipulated": reply.data.get("manipulated"),
        }
        if isinstance(reply.data.get("schema"), dict):
            try:
                out["schema_yaml"] = validate_schema(reply.data["schema"]).to_yaml()
            except SchemaError as exc:
                log.warning("the skill engine's combined schema is invalid: %s", exc)
        return out

    def check_compat(self, sources: list[tuple[str, str]]) -> dict[str, Any]:
        reply = self._get(self.keys.skills_check_compat, CompatRequest(sources=sources), DataReply)
        return dict(reply.data)

    def list_schemas(self) -> dict[str, Any]:
        reply = self._get(self.keys.skills_list, Empty(), SkillListReply)
        out = {}
        for info in reply.skills:
            try:
                schema = validate_schema(info.schema_)
            except SchemaError as exc:
                log.warning("skill %s has an invalid schema: %s", info.name, exc)
                continue
            out[schema.action_name] = schema
        return out


def _event_sink(bus: Any) -> Any:
    def emit(kind: str, payload: dict[str, Any]) -> None:
        if kind == "CommandReceived":
            bus.emit(CommandReceived(text=payload["text"], session=payload.get("session", "default")))
        elif kind == "ToolCallMade":
            call = payload["call"]
            args = (
                call.get("arguments")
                if isinstance(call.get("arguments"), dict)
                else {"raw": str(call.get("arguments"))}
            )
            bus.emit(
                ToolCallMade(
                    call=ToolCall(name=call.get("name") or "?", arguments=args),
                    attempt=payload["attempt"],
                    valid=payload["valid"],
                    error=payload.get("error"),
                )
            )
        elif kind == "SchemaGenerated":
            bus.emit(SchemaGenerated(**payload))

    return emit


def _refresh(agent: Any, port: BusPort, library: Any = None) -> None:
    """Take the skill list from the skill engine (new and combined skills become tools), and
    what each skill's roles were taught with from the library folder when this host has it
    (:mod:`.rolefit`; without it, roles fit by what their schemas name)."""
    from .rolefit import load_taught

    try:
        schemas = port.list_schemas()
    except PortError as exc:
        log.info("skill list unavailable (%s); keeping the schemas from disk", exc)
        return
    for name in list(agent.registry.skills):
        if name not in schemas:
            agent.registry.remove(name)
    for schema in schemas.values():
        agent.registry.add(schema)
    if library is not None and Path(library).is_dir():
        for name, fields in load_taught(library, schemas).items():
            agent.registry.set_taught(name, fields)


def say_reply(result: Any) -> SayReply:
    """The reply to ``agent/say``: ``ok`` only when nothing failed (a motion counts once the robot
    reported it finished, or accepted it when the caller asked not to wait); ``error`` is the
    agent's last words then, which say what went wrong."""
    failed = bool(result.failed)
    return SayReply(
        ok=not failed,
        error=(result.messages[-1] if result.messages else "failed") if failed else None,
        tool_calls=result.tool_calls,
        messages=result.messages,
        executed=[{k: v for k, v in e.items() if k != "trajectory"} for e in result.executed],
        outcome=result.outcome,
        attempts=result.attempts,
        rejected=result.rejected,
    )


@dataclasses.dataclass
class _Session:
    agent: Any
    lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)


def _warm_planner() -> None:
    """Load the offline planner's sentence model now, not on the first request.

    Why: loading it takes seconds (7 s idle; the full demo's first request took 42 s at load 12),
    and the first request is a person waiting; a request that comes meanwhile waits on the
    model's lock as it would have anyway."""
    from .embedding import EmbeddingModelError, shared_embedder

    t0 = time.monotonic()
    try:
        shared_embedder().encode(["warm up"])
    except EmbeddingModelError as exc:  # said again, to the person, on the first request
        log.warning("the offline planner's model did not load: %s", exc)
        return
    log.info("offline planner's model loaded in %.1f s", time.monotonic() - t0)


def run_service(conf: AgentConfig) -> int:
    """``skillweave agent``: answer ``say`` queries until SIGINT/SIGTERM (``conf``: where the
    bus is, the library, the model and the motion margin; the command line builds it from flags).

    A ``say`` waits for its motion's outcome (unless the request says ``wait: false``), which
    can take the motion's whole duration; meanwhile a request of the same session (a "stop!")
    is served at once by a fresh agent of that session instead of queueing behind the motion.
    """
    from shared.bus import Bus

    from .cli import build_agent

    stop = threading.Event()
    with Bus.from_config("agent", conf, ready=False) as bus:
        # the service outlives the motion (it is the commander the robot watches), so with
        # wait=False it may answer once the robot accepted; the caller then follows the events
        port = BusPort(bus, wait_margin_s=conf.motion_margin)
        sessions: dict[str, _Session] = {}
        sessions_lock = threading.Lock()

        def new_agent(session: str) -> Any:
            agent = build_agent(conf, port=port, events=_event_sink(bus))
            agent.session = session
            return agent

        library = conf.library
        plans = PlanStore()  # a dry run's predictions, which a Run with its plan id executes

        def converse(agent: Any, req: SayRequest) -> Any:
            bus.publish(
                bus.keys.agent_messages, AgentMessage(role="user", text=req.text, session=req.session)
            )
            if req.plan is not None:
                result = run_plan(plans, port, req.plan, req.session, wait=req.wait)
            else:
                _refresh(agent, port, library)
                made = port.collect_predictions()
                try:
                    result = agent.say(req.text, dry_run=req.dry_run, wait=req.wait)
                finally:
                    port.stop_collecting()
                if req.dry_run:
                    keep_dry_run(plans, req.session, result, made)
            for msg in result.messages:
                bus.publish(
                    bus.keys.agent_messages, AgentMessage(role="robot", text=msg, session=req.session)
                )
            return result

        def say(req: SayRequest) -> SayReply:
            with sessions_lock:
                s = sessions.get(req.session)
                if s is None:
                    s = sessions[req.session] = _Session(new_agent(req.session))
            if s.lock.acquire(blocking=False):
                try:
                    return say_reply(converse(s.agent, req))
                finally:
                    s.lock.release()
            log.info("session %s is busy with a motion: a fresh agent answers %r", req.session, req.text)
            return say_reply(converse(new_agent(req.session), req))

        bus.queryable(bus.keys.agent_say, SayRequest, say, workers=4)
        bus.mark_ready()  # health says ready once ``say`` is served
        log.info("agent ready on %s (backend %s)", bus.keys.agent_say, conf.backend)
        if conf.backend == "offline":
            threading.Thread(target=_warm_planner, name="warm-planner", daemon=True).start()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        wait_until_stopped(stop)
    return 0
