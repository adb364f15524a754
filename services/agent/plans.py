"""Previewed plans: what a dry run predicted, kept so that "Run" executes exactly that.

Why: a person approves the motion they were shown (the thesis' preview, 6.3). Asking the
agent again on Run plans anew — from a fresh capture, with its noise, or a scene that changed
meanwhile — so the robot could move along a path nobody saw. A dry run through the agent
service therefore keeps each predicted trajectory under a plan id (one per turn: the motions of
that turn, in order); ``agent/say`` with ``plan`` set sends those very trajectories to the robot,
sample for sample, without predicting again. A plan is refused, with the reason, when it is
**stale**: older than :data:`PLAN_TTL_S`, or when an object it was planned on has moved since
(more than :data:`MOVE_TOLERANCE_MM` or :data:`TURN_TOLERANCE_DEG`, far above perception's
noise on a still object) or is gone from the scene. A plan runs at most once.

Framework-free (no bus): :class:`PlanStore` keeps plans in the agent service's memory (a
restarted agent forgets them, and the page is told to preview again).
"""

from __future__ import annotations

import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: How long a previewed plan may wait for its Run (seconds).
PLAN_TTL_S = 120.0
#: How far an object the plan was made on may have moved (mm) before the plan is stale.
MOVE_TOLERANCE_MM = 10.0
#: How far it may have turned (degrees) before the plan is stale.
TURN_TOLERANCE_DEG = 10.0
#: Plans kept at most (the oldest goes first).
MAX_PLANS = 64


class StalePlan(Exception):
    """A plan that may not run; the message says why, in words for the person."""


@dataclass(frozen=True)
class PlanStep:
    """One motion of a plan: the skill, the prediction as the skill engine made it
    (``{"n_points", "trajectory"}``) and the objects it was predicted for (role objects with
    the poses as perceived then)."""

    skill: str
    prediction: dict[str, Any]
    objects: tuple[Any, ...]


@dataclass
class Plan:
    plan_id: str
    session: str
    steps: list[PlanStep]
    created: float  # the store's clock
    records: list[dict[str, Any]] = field(default_factory=list)  # the dry run's records


def _angle_deg(q1: Any, q2: Any) -> float:
    """The rotation between two unit quaternions (either sign convention), in degrees."""
    a, b = np.asarray(q1, float), np.asarray(q2, float)
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return float(np.degrees(2.0 * np.arccos(min(1.0, abs(float(a @ b))))))


def scene_change(planned: Sequence[Any], now: Sequence[Any]) -> list[str]:
    """What changed for the objects a plan was made on (``planned``: objects with ``name`` and a
    7-vector ``pose`` [x, y, z, quaternion]) in the scene seen now; empty when nothing did."""
    current = {o.name: np.asarray(o.pose, float) for o in now}
    changes = []
    for o in planned:
        was = np.asarray(o.pose, float)
        pose = current.get(o.name)
        if pose is None:
            changes.append(f"{o.name} is no longer in the scene")
            continue
        moved = float(np.linalg.norm(pose[:3] - was[:3])) * 1000.0
        turned = _angle_deg(pose[3:7], was[3:7])
        if moved > MOVE_TOLERANCE_MM:
            changes.append(f"{o.name} moved {moved:.0f} mm")
        elif turned > TURN_TOLERANCE_DEG:
            changes.append(f"{o.name} turned {turned:.0f}°")
    return changes


class PlanStore:
    """The previewed plans of one agent service (thread-safe; ``clock`` for tests)."""

    def __init__(
        self,
        ttl_s: float = PLAN_TTL_S,
        max_plans: int = MAX_PLANS,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if ttl_s <= 0:
            raise ValueError(f"plan lifetime must be > 0 s, got {ttl_s}")
        self.ttl_s = ttl_s
        self.max_plans = max_plans
        self.clock = clock
        self._plans: OrderedDict[str, Plan] = OrderedDict()
        self._lock = threading.Lock()

    def add(self, session: str, steps: Sequence[PlanStep], records: Sequence[dict[str, Any]] = ()) -> Plan:
        """Keep ``steps`` (one dry-run turn) under a new plan id."""
        plan = Plan(uuid.uuid4().hex, session, list(steps), self.clock(), [dict(r) for r in records])
        with self._lock:
            self._plans[plan.plan_id] = plan
            while len(self._plans) > self.max_plans:
                self._plans.popitem(last=False)
        return plan

    def take(self, plan_id: str, session: str) -> Plan:
        """The plan to run now (removed: a plan runs once); :class:`StalePlan` when it is
        unknown, of another session, or older than the lifetime."""
        with self._lock:
            plan = self._plans.get(plan_id)
            if plan is None:
                raise StalePlan(
                    "that preview is no longer known (it ran already, or the agent restarted); preview again"
                )
            if plan.session != session:
                raise StalePlan("that preview belongs to another conversation; preview again")
            del self._plans[plan_id]
        age = self.clock() - plan.created
        if age > self.ttl_s:
            raise StalePlan(
                f"the preview is {age:.0f} s old (a plan may wait {self.ttl_s:.0f} s); "
                "the scene may have changed: preview again"
            )
        return plan

    def check_scene(self, plan: Plan, now: Sequence[Any]) -> None:
        """:class:`StalePlan` when an object of the plan moved, turned or vanished."""
        planned = {o.name: o for step in plan.steps for o in step.objects}
        changes = scene_change(list(planned.values()), now)
        if changes:
            raise StalePlan(
                "the scene changed since the preview ("
                + "; ".join(changes)
                + "); nothing moved: preview again"
            )


def keep_dry_run(
    store: PlanStore,
    session: str,
    result: Any,
    predictions: Sequence[tuple[str, Sequence[Any], dict[str, Any]]],
) -> Plan | None:
    """Keep a dry-run turn's predictions (``(skill, role objects, prediction)`` in the order they
    were made) as one plan, and write its id into the turn's records (``plan_id``,
    ``plan_ttl_s``). None, and no id, when the records and the predictions do not pair up."""
    records = [r for r in result.executed if r.get("preview") is not None]
    if not predictions or len(records) != len(predictions):
        return None
    if any(r.get("skill") != p[0] for r, p in zip(records, predictions, strict=True)):
        return None
    steps = [PlanStep(skill, prediction, tuple(objects)) for skill, objects, prediction in predictions]
    plan = store.add(session, steps, records)
    for r in records:
        r["plan_id"] = plan.plan_id
        r["plan_ttl_s"] = store.ttl_s
    return plan


def run_plan(store: PlanStore, port: Any, plan_id: str, session: str, wait: bool = True) -> Any:
    """``agent/say`` with ``plan``: execute the previewed plan's own trajectories, in order, after
    checking it is not stale (its age, then a fresh capture against the objects it was made on).
    Returns the turn's :class:`~.agent.TurnResult`; a refusal is a failed turn whose message says
    why and that nothing moved."""
    from .agent import TurnResult
    from .executor import ACCEPTED, EXECUTED, PortError

    result = TurnResult(outcome="motion")
    try:
        plan = store.take(plan_id, session)
        objects, _ = port.capture_scene()
        store.check_scene(plan, objects)
    except (StalePlan, PortError) as exc:
        why = str(exc) if isinstance(exc, StalePlan) else f"I could not look at the scene first ({exc})"
        result.outcome = "failed"
        result.messages.append(f"Not running the preview: {why}")
        result.executed.append({"plan_id": plan_id, "status": "refused", "error": why})
        return result
    for step in plan.steps:
        names = [o.name for o in step.objects]
        record: dict[str, Any] = {
            "skill": step.skill,
            "frames": names,
            "predicted_points": step.prediction.get("n_points"),
            "plan_id": plan_id,
        }
        try:
            record.update(port.execute(step.skill, step.prediction, wait=wait))
        except PortError as exc:
            result.messages.append(f"I could not carry out {step.skill}: {exc}")
            result.executed.append({**record, **exc.details, "status": "failed", "error": str(exc)})
            break
        record.setdefault("status", EXECUTED if wait else ACCEPTED)
        result.executed.append(record)
        verb = "Done" if record["status"] == EXECUTED else "Started"
        result.messages.append(f"{verb}: {step.skill} with {', '.join(names)} (the previewed plan).")
    return result
