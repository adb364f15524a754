"""The agent on the bus: ``skillweave agent`` (queryable ``say``) and the port ``skillweave say`` uses.

:class:`BusPort` is the :class:`~.executor.RobotPort` over Zenoh: perception's capture verb
for the scene (and the camera image for a VLM), the skill engine's predict / combine /
compatibility verbs, the robot's execute / stop / mode verbs. Every bus failure becomes a
:class:`~.executor.PortError` with the service's own message, so the conversation reports it
instead of crashing. The service answers ``SayRequest`` with ``SayReply`` and publishes each
line of the conversation as an ``AgentMessage`` and the facts as events.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import threading
from collections.abc import Iterator
from typing import Any

from services.skills.schema import SchemaError, validate_schema
from shared.cli import wait_until_stopped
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
    ExecutionRejected,
    ModeRequest,
    NamedFrame,
    PredictReply,
    PredictRequest,
    Reply,
    RobotState,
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

from .executor import PortError

log = logging.getLogger(__name__)


def _png(rgb: Any) -> bytes | None:
    try:
        import cv2

        ok, buf = cv2.imencode(".png", rgb[..., ::-1])
        return bytes(buf) if ok else None
    except Exception:  # noqa: BLE001 - an image is optional for the planner
        return None


class BusPort:
    """The other services, reached over the bus."""

    def __init__(
        self, bus: Any, wait: bool = True, wait_margin_s: float = 30.0, time_scale: float = 1.0
    ) -> None:
        from shared.bus import BusError

        self.bus = bus
        self.wait = wait
        self.wait_margin_s = wait_margin_s
        self.time_scale = time_scale  # simulated seconds -> wall seconds (robot speed below real time)
        self.keys = bus.keys
        self._errors = (BusError,)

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
        return list(reply.scene.objects), image

    def predict(self, skill: str, frames: list[NamedFrame]) -> dict[str, Any]:
        reply = self._get(self.keys.skills_predict, PredictRequest(skill=skill, frames=frames), PredictReply)
        if reply.trajectory is None:
            raise PortError(f"the skill engine returned no trajectory for {skill}")
        return {"n_points": int(len(reply.trajectory.t)), "trajectory": reply.trajectory}

    def execute(self, skill: str, prediction: dict[str, Any]) -> dict[str, Any]:
        """Send the trajectory and wait for its outcome.

        The robot aborts and holds when the commanding process disappears, so the commander
        (this process) stays until the execution has finished, been aborted or rejected, or
        ``wait_margin_s`` past the trajectory's duration (then the robot is asked to stop).
        """
        traj = prediction["trajectory"]
        req = ExecuteRequest(trajectory=traj, skill=skill, commander=self.bus.service)
        done = threading.Event()
        outcome: dict[str, Any] = {}

        def on_event(kind: str) -> Any:
            def handle(ev: Any) -> None:
                if getattr(ev, "execution_id", None) == req.execution_id and not done.is_set():
                    outcome.update({"event": kind, **ev.model_dump(mode="json")})
                    done.set()

            return handle

        subs = [
            self.bus.subscribe(self.keys.event(t.TYPE), t, on_event(t.TYPE))
            for t in (ExecutionFinished, ExecutionAborted, ExecutionRejected)
        ]
        try:
            reply = self._get(self.keys.robot_execute, req, ExecuteReply)
            duration = float(traj.t[-1] - traj.t[0]) if len(traj.t) else 0.0
            if not self.wait:
                return {"status": "accepted by the robot", "execution_id": reply.execution_id}
            if not done.wait(duration * self.time_scale + self.wait_margin_s):
                self.stop()
                raise PortError(
                    f"execution {reply.execution_id} did not finish within "
                    f"{duration * self.time_scale + self.wait_margin_s:.0f} s; the robot was stopped"
                )
        finally:
            for sub in subs:
                sub.close()
        if outcome["event"] == "ExecutionFinished":
            return {
                "status": "executed",
                "execution_id": req.execution_id,
                "rms_error_mm": outcome.get("rms_error_mm"),
                "max_error_mm": outcome.get("max_error_mm"),
            }
        reason = outcome.get("reason") or "; ".join(outcome.get("reasons") or []) or outcome["event"]
        raise PortError(f"the robot did not complete {skill}: {reason}")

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


def _refresh(agent: Any, port: BusPort) -> None:
    """Take the skill list from the skill engine (new and combined skills become tools)."""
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


@contextlib.contextmanager
def bus_agent(args: argparse.Namespace, confirm: Any = None, service: str = "cli") -> Iterator[Any]:
    """An agent whose port is the bus (what ``skillweave say`` without ``--scene`` uses)."""
    from shared.bus import Bus

    from .cli import build_agent

    with Bus.from_args(service, args) as bus:
        port = BusPort(bus)
        agent = build_agent(args, port=port, confirm=confirm, events=_event_sink(bus))
        _refresh(agent, port)
        yield agent


def run_service(args: argparse.Namespace) -> int:
    """``skillweave agent``: answer ``say`` queries until SIGINT/SIGTERM."""
    from shared.bus import Bus

    from .cli import build_agent

    stop = threading.Event()
    with Bus.from_args("agent", args) as bus:
        # the service outlives the motion (it is the commander the robot watches), so it answers
        # as soon as the robot accepted; the caller follows ExecutionFinished/Aborted events
        port = BusPort(bus, wait=False)
        agents: dict[str, Any] = {}
        lock = threading.Lock()

        def say(req: SayRequest) -> SayReply:
            with lock:
                agent = agents.get(req.session)
                if agent is None:
                    agent = agents[req.session] = build_agent(args, port=port, events=_event_sink(bus))
                    agent.session = req.session
                _refresh(agent, port)
                bus.publish(
                    bus.keys.agent_messages, AgentMessage(role="user", text=req.text, session=req.session)
                )
                result = agent.say(req.text, dry_run=req.dry_run)
                for msg in result.messages:
                    bus.publish(
                        bus.keys.agent_messages, AgentMessage(role="robot", text=msg, session=req.session)
                    )
            return SayReply(
                ok=result.outcome != "failed",
                error=None
                if result.outcome != "failed"
                else (result.messages[-1] if result.messages else "failed"),
                tool_calls=result.tool_calls,
                messages=result.messages,
                executed=[{k: v for k, v in e.items() if k != "trajectory"} for e in result.executed],
            )

        bus.queryable(bus.keys.agent_say, SayRequest, say)
        log.info("agent ready on %s (backend %s)", bus.keys.agent_say, args.backend)
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        wait_until_stopped(stop)
    return 0
