"""Whether a motion the page ran succeeded, judged by physics: the task's ``success.live``
predicates (shared/judge.py, tasks/*.yaml) over the simulator's ``GroundTruthScene`` after it.

Why here: the agent says "Done" when the robot reports the motion finished, which is not the
same as the box standing on the can. The robot publishes the true poses once the objects have
settled after each execution (simulation only); the task of the executed skill says what
success is. The page shows both, so a person sees the difference.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

from shared.judge import judge

log = logging.getLogger(__name__)

#: Executions remembered (id -> skill) until their ground truth arrives.
MAX_PENDING = 256


class LiveJudge:
    """Remembers which skill each execution ran (``ExecutionStarted``) and judges its
    ``GroundTruthScene`` with that skill's task (None when no task names the skill)."""

    def __init__(self, tasks_folder: str | Path | None = None) -> None:
        self.tasks_folder = tasks_folder
        self._skills: OrderedDict[str, str] = OrderedDict()
        self._lock = threading.Lock()

    def started(self, execution_id: str, skill: str | None) -> None:
        if not skill:
            return
        with self._lock:
            self._skills[execution_id] = skill
            while len(self._skills) > MAX_PENDING:
                self._skills.popitem(last=False)

    def verdict(self, execution_id: str | None, objects: list[Any]) -> dict[str, Any] | None:
        """``{"task", "skill", "ok", "detail"}`` of the execution's ground truth, or None."""
        if execution_id is None:
            return None
        with self._lock:
            skill = self._skills.pop(execution_id, None)
        if skill is None:
            return None
        from shared.tasks import TaskError, registry

        try:
            task = registry(self.tasks_folder).by_skill(skill)
        except (TaskError, OSError) as exc:
            log.warning("no task registry to judge %s: %s", skill, exc)
            return None
        if task is None:
            return None
        final = {o.name: o.pose for o in objects}
        try:
            v = judge(task.judge_set("live"), final, final)
        except ValueError as exc:  # an object of the task is not in the scene
            return {"task": task.name, "skill": skill, "ok": False, "detail": f"cannot judge: {exc}"}
        return {"task": task.name, "skill": skill, "ok": bool(v.ok), "detail": v.detail}
