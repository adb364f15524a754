"""The page's actions as bus verbs: the same requests the command line sends, answered as JSON.

Why a module of its own: the Starlette app only maps URLs to these calls, so the calls can be
tested against any object with ``get``/``keys``/``service`` (a :class:`shared.bus.Bus`, or a
stand-in), and the app can be tested with a fake gateway. Nothing here keeps state or writes
files: every answer comes from the service that owns it.

Each method returns a JSON-ready dict or raises :class:`GatewayError`, whose ``status`` is the
HTTP status the page gets (400: bad input, 502: the service refused or failed, 504: no answer).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from shared.messages import (
    CaptureRequest,
    CombineRequest,
    CompatRequest,
    DataReply,
    Empty,
    EpisodeListReply,
    GuideReply,
    GuideRequest,
    HealthReply,
    ModeRequest,
    Reply,
    SayReply,
    SayRequest,
    SceneReply,
    SkillListReply,
    StateReply,
    StopRequest,
    TeachRequest,
    TrainRequest,
)

from .encoding import to_jsonable

#: The services whose health the page shows (in this order).
HEALTH_SERVICES = ("robot", "perception", "skills", "agent", "recorder")
#: Modes the page may ask for (``robot/mode``); releasing an e-stop is ``hold``, which the robot
#: allows only when it is safe (it answers an error otherwise, shown as it is).
PAGE_MODES = ("hold", "idle", "zero_gravity")
#: How long a ``say`` may take: a motion is waited for until the robot reports its end.
SAY_TIMEOUT_S = 900.0
#: The demonstration verbs the teach panel may send (``run``, the simulated teacher, is the CLI's).
TEACH_VERBS = ("start", "pause", "resume", "stop", "cancel", "gripper_open", "gripper_close")
#: The largest jog twist component the page may send (m/s, rad/s); the robot caps at a person's.
MAX_JOG = 1.5
#: How long training may take (the skill engine answers when the skill is written).
TRAIN_TIMEOUT_S = 300.0


class GatewayError(Exception):
    """A page action that failed; ``status`` is the HTTP status to answer with."""

    def __init__(self, message: str, status: int = 502) -> None:
        super().__init__(message)
        self.status = status


def _text(value: Any, what: str, max_len: int) -> str:
    if not isinstance(value, str) or not value.strip():
        raise GatewayError(f"{what} must be a non-empty string", 400)
    if len(value) > max_len:
        raise GatewayError(f"{what} is longer than {max_len} characters", 400)
    return value.strip()


def _sources(raw: Any) -> list[tuple[str, str]]:
    """``[[skill, field], ...]`` (at least two) as the skill engine takes them."""
    if not isinstance(raw, Sequence) or isinstance(raw, str) or len(raw) < 2:
        raise GatewayError("sources must be a list of at least two [skill, field] pairs", 400)
    out = []
    for i, pair in enumerate(raw):
        if not (isinstance(pair, Sequence) and not isinstance(pair, str) and len(pair) == 2):
            raise GatewayError(f"sources[{i}] must be a [skill, field] pair", 400)
        out.append((_text(pair[0], f"sources[{i}][0]", 200), _text(pair[1], f"sources[{i}][1]", 200)))
    return out


class Gateway:
    """The verbs behind the page, over ``bus`` (a :class:`shared.bus.Bus` of service ``web``)."""

    def __init__(self, bus: Any) -> None:
        self.bus = bus
        self.keys = bus.keys

    def _get(self, key: str, request: Any, reply_type: Any, timeout: float | None = None) -> Any:
        from shared.bus import BusError, BusTimeout, NoResponder, RemoteError

        try:
            return self.bus.get(key, request, reply_type, timeout=timeout)
        except NoResponder:
            service = key.split("/")[2] if key.count("/") >= 3 else key
            raise GatewayError(f"the {service} service is not running (nobody answers {key})", 502) from None
        except BusTimeout as exc:
            raise GatewayError(str(exc), 504) from None
        except RemoteError as exc:
            reply = getattr(exc, "reply", None)
            message = (getattr(reply, "error", None) or str(exc)) if reply is not None else str(exc)
            err = GatewayError(message, 502)
            data = getattr(reply, "data", None)
            if isinstance(data, Mapping) and data.get("report") is not None:
                err.report = to_jsonable(data["report"])  # type: ignore[attr-defined]
            raise err from None
        except BusError as exc:
            raise GatewayError(str(exc), 502) from None

    # -- conversation ---------------------------------------------------------------------
    def say(self, body: Mapping[str, Any]) -> dict[str, Any]:
        """``agent/say``: ``{"text", "session"?, "dry_run"?, "plan"?}``; the agent's reply as it is
        (a dry run's records carry the predicted path, ``preview``, and the ``plan_id`` that
        ``plan`` names on Run: the agent then executes exactly that plan, or says why it is stale)."""
        text = _text(body.get("text"), "text", 4000)
        session = _text(body.get("session") or "web", "session", 200)
        dry_run = bool(body.get("dry_run", False))
        plan = body.get("plan")
        if plan is not None:
            plan = _text(plan, "plan", 64)
            if dry_run:
                raise GatewayError("a plan is run, not previewed again: leave out dry_run", 400)
        req = SayRequest(text=text, dry_run=dry_run, session=session, plan=plan)
        from shared.bus import BusError, NoResponder

        try:
            reply = self.bus.get(
                self.keys.agent_say, req, SayReply, timeout=SAY_TIMEOUT_S, raise_on_error=False
            )
        except NoResponder:
            raise GatewayError("the agent service is not running (start the stack: skillweave up)") from None
        except BusError as exc:
            raise GatewayError(f"the agent service did not answer: {exc}", 504) from None
        out: dict[str, Any] = to_jsonable(reply)
        out["dry_run"] = dry_run
        return out

    # -- the robot --------------------------------------------------------------------------
    def estop(self, body: Mapping[str, Any]) -> dict[str, Any]:
        reason = str(body.get("reason") or "e-stop button on the web page")[:200]
        self._get(self.keys.robot_estop, StopRequest(source=self.bus.service, reason=reason), Reply)
        return {"ok": True}

    def mode(self, body: Mapping[str, Any]) -> dict[str, Any]:
        mode = body.get("mode")
        if mode not in PAGE_MODES:
            raise GatewayError(f"mode must be one of {', '.join(PAGE_MODES)}", 400)
        self._get(self.keys.robot_mode, ModeRequest(mode=mode), Reply)
        return {"ok": True, "mode": mode}

    def guide(self, body: Mapping[str, Any]) -> dict[str, Any]:
        """``robot/guide``: one jog push, ``{"twist": [vx, vy, vz, wx, wy, wz], "frame"?}`` (m/s,
        rad/s). The page streams these while a jog input is held; the robot lets go by itself
        0.1 s after the last one (its dead-man lease), so nothing here has to stop it."""
        twist = body.get("twist")
        if not (isinstance(twist, Sequence) and not isinstance(twist, str) and len(twist) == 6):
            raise GatewayError("twist must be 6 numbers [vx, vy, vz, wx, wy, wz]", 400)
        values = []
        for i, v in enumerate(twist):
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not math.isfinite(v)
                or abs(v) > MAX_JOG
            ):
                raise GatewayError(f"twist[{i}] must be a finite number within ±{MAX_JOG}", 400)
            values.append(float(v))
        frame = body.get("frame", "base")
        if frame not in ("base", "ee"):
            raise GatewayError("frame must be base or ee", 400)
        import numpy as np

        reply = self._get(
            self.keys.robot_guide, GuideRequest(twist=np.array(values), frame=frame), GuideReply, timeout=1.0
        )
        return {"ok": True, "lease_s": float(reply.lease_s), "limited": bool(reply.limited)}

    def teach(self, body: Mapping[str, Any]) -> dict[str, Any]:
        """``robot/teach``: a demonstration verb (start needs the task; the robot records the
        scene at the start and refuses what is not possible now, with its reason)."""
        verb = body.get("verb")
        if verb not in TEACH_VERBS:
            raise GatewayError(f"verb must be one of {', '.join(TEACH_VERBS)}", 400)
        task = body.get("task")
        task = _text(task, "task", 100) if task not in (None, "") else None
        if verb == "start" and task is None:
            raise GatewayError("start needs the task being demonstrated", 400)
        self._get(self.keys.robot_teach, TeachRequest(verb=verb, task=task), Reply, timeout=10.0)
        return {"ok": True, "verb": verb, "task": task}

    def tasks(self) -> dict[str, Any]:
        """The task registry (tasks/*.yaml): what a demonstration can be of, with its skill."""
        from shared.tasks import TaskError, registry

        try:
            reg = registry()
        except TaskError as exc:
            raise GatewayError(f"the task registry cannot be read: {exc}", 502) from None
        return {"tasks": [{"name": n, "skill": reg.get(n).skill} for n in reg.names()]}

    def demonstrations(self, task: str) -> dict[str, Any]:
        """The recorded demonstrations of ``task`` (the recorder's episodes), oldest first."""
        task = _text(task, "task", 100)
        reply = self._get(self.keys.recorder_episodes, Empty(), EpisodeListReply)
        demos = [e for e in reply.episodes if e.kind == "demonstration" and e.task == task and e.complete]
        return {"task": task, "count": len(demos), "episodes": to_jsonable(demos[-200:])}

    def train(self, body: Mapping[str, Any]) -> dict[str, Any]:
        """``skills/train``: the task's skill from its recorded demonstrations (the skill engine
        reads them from the recordings and derives the frames from each start scene)."""
        from shared.tasks import TaskError, get_task

        task = _text(body.get("task"), "task", 100)
        try:
            skill = get_task(task).skill
        except (TaskError, KeyError) as exc:
            raise GatewayError(f"unknown task {task!r}: {exc}", 400) from None
        episodes = [e["episode_id"] for e in self.demonstrations(task)["episodes"]]
        if len(episodes) < 2:
            raise GatewayError(f"{task} has {len(episodes)} demonstration(s); train needs at least 2", 400)
        hyper: dict[str, float | int | str] = {"overwrite": 1} if body.get("overwrite") else {}
        req = TrainRequest(name=skill, episodes=episodes, hyper=hyper)
        reply = self._get(self.keys.skills_train, req, DataReply, timeout=TRAIN_TIMEOUT_S)
        return {
            "ok": True,
            "skill": skill,
            "demonstrations": len(episodes),
            "result": to_jsonable(reply.data),
        }

    def state(self) -> dict[str, Any]:
        reply = self._get(self.keys.robot_state, Empty(), StateReply)
        if reply.state is None:
            raise GatewayError("the robot has published no state yet", 502)
        s = reply.state
        return {"mode": s.mode, "gripper": float(s.gripper), "ee_pose": to_jsonable(s.ee_pose)}

    # -- the scene --------------------------------------------------------------------------
    def scene(self) -> dict[str, Any]:
        """``perception/capture``: the objects perception sees now."""
        reply = self._get(self.keys.perception_capture, CaptureRequest(), SceneReply)
        if reply.scene is None:
            raise GatewayError("perception answered without a scene", 502)
        return {"stamp": reply.scene.stamp, "objects": to_jsonable(reply.scene.objects)}

    # -- skills -----------------------------------------------------------------------------
    def skills(self) -> dict[str, Any]:
        reply = self._get(self.keys.skills_list, Empty(), SkillListReply)
        return {"skills": to_jsonable(reply.skills), "broken": to_jsonable(reply.broken)}

    def check_compat(self, body: Mapping[str, Any]) -> dict[str, Any]:
        reply = self._get(
            self.keys.skills_check_compat, CompatRequest(sources=_sources(body.get("sources"))), DataReply
        )
        return {"report": to_jsonable(reply.data)}

    def combine(self, body: Mapping[str, Any]) -> dict[str, Any]:
        sources = _sources(body.get("sources"))
        name = body.get("name")
        name = _text(name, "name", 200) if name not in (None, "") else None
        manipulate = body.get("manipulate", "auto")
        if manipulate not in ("auto", "on", "off"):
            raise GatewayError("manipulate must be auto, on or off", 400)
        req = CombineRequest(sources=sources, name=name, manipulate=manipulate)
        reply = self._get(self.keys.skills_combine, req, DataReply)
        return to_jsonable(reply.data)  # type: ignore[no-any-return]

    # -- recordings and health --------------------------------------------------------------
    def episodes(self) -> dict[str, Any]:
        reply = self._get(self.keys.recorder_episodes, Empty(), EpisodeListReply)
        return {"episodes": to_jsonable(reply.episodes[-200:])}

    def health(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in HEALTH_SERVICES:
            try:
                reply = self._get(self.keys.health(name), Empty(), HealthReply, timeout=1.0)
            except GatewayError as exc:
                out[name] = {"ready": False, "healthy": False, "error": str(exc)}
                continue
            status = reply.status
            out[name] = {
                "ready": bool(status and status.ready),
                "healthy": bool(status and status.healthy),
            }
        return {"services": out}
