"""``skillweave demo``: the main job — the real stack as processes, taught, then talked to.

What happens, in order (each step printed as it goes):

1. Start the services as child processes over Zenoh on a private port and robot id (so a
   demo never talks to another stack on the same machine): recorder (MCAP episodes into
   ``WORKDIR/recordings``), robot (the MuJoCo simulation), perception (RGB-D pipeline on the
   simulated camera), skills (TP-KMP library in ``WORKDIR/skills``), agent (offline planner),
   and the viewer bridge saving ``WORKDIR/demo.rrd``.
2. Teach each skill by simulated kinesthetic demonstration through the robot's ``teach`` verb
   (perception poses the scene at each start); only demonstrations the physics judged
   successful are used.
3. Generate each schema (offline: from the task's description, as a person would type it),
   publish it as a ``SchemaGenerated`` event, and train through the skills service.
4. The conversation: for each turn the robot lays out a new random scene (sim-only verb), the
   request goes to the agent's ``say`` verb, the robot executes what the agent chose, and the
   outcome is judged from the simulator's true poses (``robot/sim_scene``), never from what the
   agent or the robot report.
5. Print the table and where the recordings and the ``.rrd`` are; stop every process.
"""

from __future__ import annotations

import json
import os
import re
import sys
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shared.judge import Tracker, judge
from shared.tasks import get_task, registry

from .processes import SERVICES, demo_supervisor, service_command

if TYPE_CHECKING:
    from shared.config import DemoConfig


class DemoError(RuntimeError):
    """The demo could not run (a service did not start, teaching failed...)."""


@dataclass
class Turn:
    prompt: str
    layout: str  # which scene the robot lays out first: box_cans | ring
    expect: str  # motion | clarification | no_skill | combination
    judge: str | None = None  # the task whose ``success.live`` predicates judge it (by physics)


FULL_TURNS = [
    Turn("place the cracker box on the coffee can", "box_cans", "motion", "grasp_and_place"),
    Turn("pour the crackers into the coffee can", "pour", "motion", "grasp_and_pour"),
    Turn("put the crackers on the can", "box_cans", "clarification"),
    Turn("water the plants", "box_cans", "no_skill"),
    # combine and run in one request through the agent: CombineSkills, then the new skill on the
    # ring (on its holder) and the unit, validated and role-checked; judged by physics
    Turn(
        "Merge SkillGraspAndPlace and SkillInsertRing using the object to grasp and the measurement unit, "
        "then put the bearing ring into the measurement unit",
        "ring",
        "motion",
        "insert_ring",
    ),
]
QUICK_TURNS = [FULL_TURNS[0], FULL_TURNS[2], FULL_TURNS[3]]


def tasks_to_teach(turns: Sequence[Turn]) -> list[str]:
    """The registry's tasks the ``turns`` need taught, in the order they first need them: the
    task a turn is judged by, and the tasks teaching the skills a turn names (a combination)."""
    reg = registry()
    out: list[str] = []
    for turn in turns:
        at = {
            t.name: m.start() for t in reg.tasks.values() if (m := re.search(rf"\b{t.skill}\b", turn.prompt))
        }
        for task in [*([turn.judge] if turn.judge else []), *sorted(at, key=at.__getitem__)]:
            if task not in out:
                out.append(reg.get(task).name)
    return out


@dataclass
class TurnRecord:
    prompt: str
    tool_calls: list[str] = field(default_factory=list)
    executed: str = ""
    expected: str = ""
    success: bool | None = None  # None: nothing to judge by physics
    judged: str = ""
    seconds: float = 0.0
    #: what the agent said the turn came to (``SayReply.outcome``)
    outcome: str = ""
    #: the turn did what the script expects of it (:func:`expectation_met`); the demo fails if not
    met: bool = False
    unmet: str = ""

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


# ---------------------------------------------------------------------------------------
# the job
# ---------------------------------------------------------------------------------------


class DemoRun:
    def __init__(
        self, workdir: Path, seed: int, quick: bool, out: Callable[[str], None], calibration: Path
    ) -> None:
        from shared.bus import free_port

        self.workdir = workdir
        self.seed = seed
        self.quick = quick
        self.say = out
        self.robot_id = f"demo{uuid.uuid4().hex[:6]}"
        self.port = free_port()
        self.speed = 0.0
        self.stack = demo_supervisor(workdir, self.robot_id, self.port, calibration)
        self.bus: Any = None
        self._events: list[Any] = []
        self._cond = threading.Condition()
        self.rows: list[TurnRecord] = []
        self.timings: dict[str, float] = {}

    # -- bus helpers ---------------------------------------------------------------------
    def _on_event(self, msg: Any) -> None:
        with self._cond:
            self._events.append(msg)
            self._cond.notify_all()

    def wait_for(self, pred: Callable[[Any], bool], timeout: float, what: str) -> Any:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for ev in self._events:
                    if pred(ev):
                        return ev
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DemoError(f"timed out after {timeout:.0f} s waiting for {what}")
                self._cond.wait(min(left, 1.0))
                dead = self.stack.exited()
                if dead:
                    raise DemoError(
                        f"service(s) {', '.join(dead)} exited:\n"
                        + "\n".join(self.stack.log_tail(d) for d in dead)
                    )

    def truth(self) -> dict[str, np.ndarray]:
        from shared.messages import Empty, SimSceneReply

        reply = self.bus.get(self.bus.keys.robot_scene, Empty(), SimSceneReply, timeout=5.0)
        return {o.name: np.asarray(o.pose, float) for o in reply.objects}

    # -- steps ---------------------------------------------------------------------------
    def start(self) -> None:
        from shared.bus import Bus
        from shared.messages import Event

        os.environ["SKILLWEAVE_BUS_PORT"] = str(self.port)
        (self.workdir / "skills").mkdir(parents=True, exist_ok=True)
        (self.workdir / "recordings").mkdir(parents=True, exist_ok=True)
        self.bus = Bus("cli", self.robot_id)
        self.bus.subscribe(self.bus.keys.events_all, Event, self._on_event)
        t0 = time.monotonic()
        for name in (*SERVICES, "viewer"):
            self.stack.start(name, service_command(name, self.workdir, self.speed))
        for name in (*SERVICES, "viewer"):
            if not self.bus.wait_alive(name, timeout=180.0):
                raise DemoError(f"{name} did not come up within 180 s:\n{self.stack.log_tail(name)}")
            self.say(f"  {name} is up ({time.monotonic() - t0:.0f} s)")
        self.timings["start_s"] = time.monotonic() - t0

    def teach(self, task: str, n: int) -> list[Any]:
        """``n`` successful demonstrations of ``task``, one at a time: this job lays out each
        scene, captures it from perception and hands it to the robot's teach verb
        (:func:`services.robot.teach_client.request_demonstration`)."""
        from services.robot.teach_client import request_demonstration
        from shared.messages import DemonstrationRecorded, EpisodeStopped

        good: list[Any] = []
        batch = 0
        while len(good) < n:
            if batch >= 3:
                raise DemoError(f"only {len(good)} of {n} demonstrations of {task} succeeded")
            want = n - len(good)
            seed = self.seed * 100 + batch
            batch += 1
            seen: set[str] = set()
            for k in range(want):
                with self._cond:
                    start = len(self._events)
                request_demonstration(self.bus, task, seed, k)

                def new_stop(ev: Any, s: int = start, done: frozenset[str] = frozenset(seen)) -> bool:
                    return (
                        isinstance(ev, EpisodeStopped)
                        and ev.episode_id.startswith(f"demo_{task}")
                        and ev.episode_id not in done
                        and self._events.index(ev) >= s
                    )

                stopped = self.wait_for(new_stop, timeout=300.0, what=f"a demonstration of {task}")
                seen.add(stopped.episode_id)
                with self._cond:
                    rec = next(
                        (
                            e
                            for e in self._events
                            if isinstance(e, DemonstrationRecorded) and e.episode_id == stopped.episode_id
                        ),
                        None,
                    )
                if rec is None and stopped.outcome == "completed":
                    ep_id: str = stopped.episode_id

                    def recorded(e: Any, i: str = ep_id) -> bool:
                        return isinstance(e, DemonstrationRecorded) and e.episode_id == i

                    rec = self.wait_for(
                        recorded,
                        timeout=10.0,
                        what=f"the recording of {stopped.episode_id}",
                    )
                ok = stopped.outcome == "completed" and rec is not None
                self.say(
                    f"  demonstration {len(good) + 1 if ok else '-'} of {task}: "
                    f"{'ok' if ok else 'FAILED'} ({stopped.reason})"
                )
                if ok:
                    good.append(rec)
        return good

    def train(self, task: str, demos: list[Any]) -> None:
        from services.agent.schema_gen import schema_from_description
        from shared.messages import DataReply, DemonstrationData, SchemaGenerated, TrainRequest

        spec = get_task(task)
        schema = schema_from_description(spec.skill, spec.description, spec.schema_fields())
        self.bus.emit(
            SchemaGenerated(
                skill=schema.action_name, schema_yaml=schema.to_yaml(), attempts=1, backend="offline"
            )
        )
        # the scene at each start: the skills service turns the task's objects into task frames
        data = [DemonstrationData.of_recording(d) for d in demos]
        reply = self.bus.get(
            self.bus.keys.skills_train,
            TrainRequest(name=spec.skill, demos=data, schema_yaml=schema.to_yaml(), hyper={"overwrite": 1}),
            DataReply,
            timeout=300.0,
        )
        self.say(f"  trained {reply.data.get('name')} from {reply.data.get('n_demos')} demonstrations")

    def layout(self, kind: str, index: int) -> dict[str, np.ndarray]:
        from shared.messages import SimLayoutRequest, SimSceneReply

        req = SimLayoutRequest(layout=kind, seed=self.seed * 1000 + index)  # type: ignore[arg-type]
        reply = self.bus.get(self.bus.keys.robot_sim_layout, req, SimSceneReply, timeout=30.0)
        return {o.name: np.asarray(o.pose, float) for o in reply.objects}

    def turn(self, k: int, turn: Turn) -> TurnRecord:
        from shared.messages import (
            ExecutionAborted,
            ExecutionFinished,
            ExecutionRejected,
            SayReply,
            SayRequest,
        )

        rec = TurnRecord(turn.prompt, expected=turn.expect)
        t0 = time.monotonic()
        self.layout(turn.layout, k)
        time.sleep(0.3)  # the perception copy syncs from the robot's state stream
        reply = self.bus.get(
            self.bus.keys.agent_say,
            SayRequest(text=turn.prompt, session=f"demo{k}", wait=False),  # it follows the motion itself
            SayReply,
            timeout=240.0,
            raise_on_error=False,
        )
        rec.tool_calls = [
            f"{c.name}({', '.join(f'{a}={v}' for a, v in c.arguments.items())})" for c in reply.tool_calls
        ]
        ids = [e.get("execution_id") for e in reply.executed if e.get("execution_id")]
        notes = [
            str(e.get("status", e.get("action", ""))) + (f": {e['error']}" if e.get("error") else "")
            for e in reply.executed
        ]
        # the turn's judge (the task file's ``success.live``); a tilt over a container is watched
        # while the motion runs, polling the simulator's true poses
        live = get_task(turn.judge).judge_set("live") if turn.judge is not None else ()
        tracked = any(p.kind in Tracker.KINDS for p in live)
        tracker: Tracker | None = None
        outcome = []
        for ex_id in ids:
            deadline = time.monotonic() + 300.0
            done = None
            while done is None and time.monotonic() < deadline:
                with self._cond:
                    done = next(
                        (
                            e
                            for e in self._events
                            if isinstance(e, (ExecutionFinished, ExecutionAborted, ExecutionRejected))
                            and e.execution_id == ex_id
                        ),
                        None,
                    )
                if done is None:
                    if tracked:
                        t = self.truth()
                        tracker = tracker or Tracker.for_predicates(live, t)
                        for n in tracker.watched:
                            if n in t:
                                tracker.observe_pose(n, t[n])
                    time.sleep(0.05)
            if done is None:
                raise DemoError(f"execution {ex_id} did not finish within 300 s")
            outcome.append(
                "finished"
                if isinstance(done, ExecutionFinished)
                else f"{type(done).__name__}: {getattr(done, 'reason', getattr(done, 'reasons', ''))}"
            )
        time.sleep(1.0)  # let the objects come to rest
        rec.executed = (
            "; ".join(outcome)
            if outcome
            else ("; ".join(n for n in notes if n) or (reply.messages[0][:80] if reply.messages else ""))
        )
        if turn.judge is not None:
            truth = self.truth()
            if tracked and tracker is None:
                tracker = Tracker.for_predicates(live, truth)  # nothing moved while watched
            verdict = judge(live, truth, tracker.start if tracker else truth, tracker)
            rec.success, rec.judged = verdict.ok, verdict.detail
            if not ids:
                rec.success = False
                rec.judged = "nothing was executed; " + rec.judged
        else:
            rec.judged = reply.messages[0][:100] if reply.messages else ""
        rec.outcome = reply.outcome
        rec.met, rec.unmet = expectation_met(turn.expect, rec.outcome, len(ids), rec.success)
        rec.seconds = time.monotonic() - t0
        return rec

    def run(self, turns: Sequence[Turn], tasks: Sequence[str]) -> None:
        t0 = time.monotonic()
        self.say(
            f"starting the stack (robot id {self.robot_id}, bus port {self.port}, workdir {self.workdir})"
        )
        self.start()
        for task in tasks:
            n = get_task(task).demonstrations
            self.say(f"teaching {task}: {n} simulated kinesthetic demonstrations with perception")
            t1 = time.monotonic()
            demos = self.teach(task, n)
            self.train(task, demos)
            self.timings[f"teach_{task}_s"] = time.monotonic() - t1
        for k, turn in enumerate(turns):
            self.say(f"turn {k + 1}/{len(turns)}: {turn.prompt!r}")
            row = self.turn(k, turn)
            self.rows.append(row)
            verdict = "" if row.success is None else (" -> SUCCESS" if row.success else " -> FAILED")
            self.say(
                f"  {', '.join(row.tool_calls) or '(no tool call)'}: {row.executed}{verdict} {row.judged}"
            )
            if not row.met:
                self.say(f"  turn {k + 1} NOT AS EXPECTED: {row.unmet}")
        self.timings["total_s"] = time.monotonic() - t0

    def close(self) -> dict[str, int | None]:
        """Stop every process one by one in reverse start order (the recorder last, so it writes
        everything), 20 s each before escalating; their exit codes."""
        if self.bus is not None:
            try:
                self.bus.close()
            except Exception:  # noqa: BLE001
                pass
        self.stack.stop(grace=20.0, one_by_one=True)
        self.stack.out.close()
        return self.stack.exit_codes()


def expectation_met(expect: str, outcome: str, executions: int, success: bool | None) -> tuple[bool, str]:
    """Whether a turn did what the script expects of it, and if not, why (said to the person).

    A motion turn must have moved (at least one execution) and succeeded by physics; a turn that
    expects a question, a refusal or a combination must have come to that outcome *and* moved
    nothing: a robot that moves where the script expects a question (two cans, "the can") is a
    failed turn even if what it did happened to succeed.
    """
    if expect in ("motion", "direct"):
        if executions == 0:
            return (
                False,
                f"expected a motion, but nothing was executed (the agent's outcome: {outcome or '-'})",
            )
        if success is not True:
            return False, "the motion did not succeed by physics"
        return True, ""
    if executions:
        return False, f"expected {expect}, but the robot moved ({executions} execution(s))"
    if outcome != expect:
        return False, f"expected {expect}, the agent's outcome was {outcome or '-'}"
    return True, ""


def format_table(rows: Sequence[TurnRecord]) -> str:
    """The result table: prompt -> tool call -> executed -> success judged by physics."""
    from shared.tables import render_table

    head = ["prompt", "tool call", "executed", "success (physics)", "as expected"]
    body = []
    for r in rows:
        verdict = "-" if r.success is None else ("yes" if r.success else "NO")
        body.append(
            [
                r.prompt[:48],
                "; ".join(r.tool_calls)[:70] or "-",
                r.executed[:40] or "-",
                f"{verdict} {r.judged}"[:70],
                "yes" if r.met else f"NO: {r.unmet}"[:60],
            ]
        )
    return "\n".join(render_table(head, body, ruled=True))


def run_demo(conf: DemoConfig, emit: Callable[[str], None] | None = None) -> int:
    """Run the demo; each progress line (time-stamped) goes to ``emit`` (default: stdout).
    A failure is also said on stderr."""
    workdir = Path(conf.workdir).resolve()
    workdir.mkdir(parents=True, exist_ok=True)
    quick = conf.quick
    turns = QUICK_TURNS if quick else FULL_TURNS
    tasks = tasks_to_teach(turns)

    def out(msg: str) -> None:
        line = f"[{time.strftime('%H:%M:%S')}] {msg}"
        if emit is not None:
            emit(line)
        else:
            print(line, flush=True)

    run = DemoRun(workdir, conf.seed, quick, out, calibration=conf.calibration)
    failed: str | None = None
    try:
        run.run(turns, tasks)
    except (DemoError, Exception) as exc:  # noqa: BLE001 - report, then stop every process
        failed = f"{type(exc).__name__}: {exc}"
        out(f"demo stopped: {failed}")
        print(f"error: demo stopped: {failed}", file=sys.stderr, flush=True)
    finally:
        codes = run.close()
    print()
    print(format_table(run.rows))
    print()
    print(f"recordings: {workdir / 'recordings'} (MCAP, one file per episode)")
    print(f"rerun view: {workdir / 'demo.rrd'} (open with: rerun {workdir / 'demo.rrd'})")
    print(f"skills:     {workdir / 'skills'}")
    print(f"logs:       {workdir / 'logs'}")
    total = run.timings.get("total_s")
    if total is not None:
        print(f"wall time:  {total:.0f} s")
    unmet = [f"turn {k + 1}: {r.unmet}" for k, r in enumerate(run.rows) if not r.met]
    if failed is None and unmet:
        failed = "turns not as expected: " + "; ".join(unmet)
        print(f"error: {failed}", file=sys.stderr, flush=True)
    summary = {
        "ok": failed is None,
        "error": failed,
        "workdir": str(workdir),
        "robot_id": run.robot_id,
        "rows": [r.to_json() for r in run.rows],
        "timings": {k: round(v, 1) for k, v in run.timings.items()},
        "exit_codes": codes,
    }
    (workdir / "demo.json").write_text(json.dumps(summary, indent=2))
    if conf.json:
        print(json.dumps(summary))
    return 0 if failed is None else 1
