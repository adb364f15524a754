"""``skillweave eval``: teach a skill, then run it on novel randomised scenes and count what happened.

Each run teaches the skill from scratch by simulated kinesthetic demonstration (perception posing
the scene at each demonstration's start), trains the TP-KMP, and then executes it on new scenes
(wider placements and every yaw, inside the workspace) with perception in the loop. The physics
judges every episode; failures are counted by reason.

The camera calibration perception needs is read from (and, the first time, made at)
:func:`shared.config.calibration_file`: the user's data folder unless a file is named — never a
``calibration/`` folder in whatever directory eval runs from.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from services.demo import inproc

#: what ``--skill`` accepts for the combination (the tasks' names come from the registry)
COMBINATION_ALIASES: dict[str, str] = {
    "grasp_and_insert": "grasp_and_insert",
    "graspandinsert": "grasp_and_insert",
    "graspandinsertring": "grasp_and_insert",
    "skillgraspandinsertring": "grasp_and_insert",
    "combined": "grasp_and_insert",
}


def skill_aliases() -> dict[str, str]:
    """What ``--skill`` accepts → the teaching task (or the combination): every task of the
    registry by its name, its name without underscores and its skill's name, lower case."""
    from shared.tasks import registry

    out: dict[str, str] = {}
    for spec in registry().tasks.values():
        for alias in (spec.name, spec.name.replace("_", ""), spec.skill.lower()):
            out[alias] = spec.name
    out.update(COMBINATION_ALIASES)
    return out


def resolve_skill(name: str) -> str:
    aliases = skill_aliases()
    key = name.strip().lower().replace("-", "_")
    if key in aliases:
        return aliases[key]
    if key.replace("_", "") in aliases:
        return aliases[key.replace("_", "")]
    raise inproc.EvalError(f"unknown skill {name!r}; evaluable: {', '.join(sorted(set(aliases.values())))}")


@dataclass
class EvalReport:
    skill: str
    task: str
    episodes: int
    demos: int
    seed: int
    perception: bool
    successes: int = 0
    failures: dict[str, int] = field(default_factory=dict)
    results: list[inproc.EpisodeResult] = field(default_factory=list)
    teach_s: float = 0.0
    train_s: float = 0.0
    eval_s: float = 0.0
    compatibility: dict[str, Any] = field(default_factory=dict)

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "skill": self.skill,
            "task": self.task,
            "episodes": self.episodes,
            "demos": self.demos,
            "seed": self.seed,
            "perception": self.perception,
            "successes": self.successes,
            "success_rate": self.success_rate,
            "failures": self.failures,
            "teach_s": round(self.teach_s, 1),
            "train_s": round(self.train_s, 1),
            "eval_s": round(self.eval_s, 1),
            "compatibility": self.compatibility,
            "results": [r.to_json() for r in self.results],
        }


def evaluate(
    skill: str,
    episodes: int,
    seed: int = 0,
    demos: int | None = None,
    perception: bool = True,
    library: Path | None = None,
    progress: Callable[[str], None] | None = None,
    calibration: Path | None = None,
) -> EvalReport:
    """Teach, train and evaluate ``skill`` on ``episodes`` novel scenes (see the module docstring).

    ``calibration``: the camera calibration file (default :func:`shared.config.calibration_file`)."""
    from shared.config import calibration_file

    if episodes < 1:
        raise inproc.EvalError(f"--episodes must be at least 1, got {episodes}")
    task = resolve_skill(skill)
    cal = calibration_file(calibration)
    if task == "grasp_and_insert":
        return evaluate_combined(episodes, seed, perception, library, progress, cal)
    from shared.tasks import get_task

    spec = get_task(task)
    n_demos = demos if demos is not None else spec.demonstrations
    if n_demos < 1:
        raise inproc.EvalError(f"--demos must be at least 1, got {n_demos}")
    say = progress or (lambda _m: None)
    report = EvalReport(spec.skill, task, episodes, n_demos, seed, perception)
    bench = inproc.SimBench(spec.world_objects, perception=perception, calibration=cal)
    t0 = time.perf_counter()
    say(f"teaching {task} with {n_demos} simulated demonstrations (seed {seed})")
    runs = bench.teach(task, n_demos, seed, progress=say)
    t1 = time.perf_counter()
    report.teach_s = t1 - t0
    lib = library or Path(tempfile.mkdtemp(prefix="skillweave-eval-"))
    model = inproc.train(task, inproc.demonstrations_from_runs(task, runs), lib)
    t2 = time.perf_counter()
    report.train_s = t2 - t1
    say(f"trained {model.name} in {report.train_s:.1f} s; evaluating on {episodes} new scenes")
    _run_episodes(report, episodes, lambda i: inproc.run_episode(bench, task, model, i, seed), say)
    report.eval_s = time.perf_counter() - t2
    return report


def evaluate_combined(
    episodes: int,
    seed: int,
    perception: bool,
    library: Path | None,
    progress: Callable[[str], None] | None,
    calibration: Path | None = None,
) -> EvalReport:
    """Teach the combination's source tasks (grasp-and-place 4, insert-ring 6), combine the grasp
    frame of the first with the second (no new demonstration) and run the combination: pick the
    ring, insert it."""
    from services.skills.library import combine_skills
    from shared.tasks import get_task

    say = progress or (lambda _m: None)
    from shared.config import calibration_file

    bench = inproc.SimBench(
        inproc.COMBINED_WORLD, perception=perception, calibration=calibration_file(calibration)
    )
    report = EvalReport(inproc.COMBINED_NAME, "grasp_and_insert", episodes, 10, seed, perception)
    lib = library or Path(tempfile.mkdtemp(prefix="skillweave-eval-"))
    t0 = time.perf_counter()
    for task in inproc.combined_tasks():  # the combination's sources, taught as their tasks say
        n = get_task(task).demonstrations
        say(f"teaching {task} with {n} simulated demonstrations (seed {seed})")
        runs = bench.teach(task, n, seed, progress=say)
        inproc.train(task, inproc.demonstrations_from_runs(task, runs), lib)
    t1 = time.perf_counter()
    report.teach_s = t1 - t0
    from services.skills.errors import CompatibilityError

    try:
        skill, compat = combine_skills(
            lib, inproc.COMBINED_SOURCES, name=inproc.COMBINED_NAME, overwrite=True
        )
    except CompatibilityError as exc:
        raise inproc.EvalError(f"the skill engine refuses the combination: {exc}") from None
    report.train_s = time.perf_counter() - t1
    report.compatibility = {"verdict": compat.verdict, "reasons": list(compat.reasons)}
    say(f"combined {skill.name}: compatibility {compat.verdict} ({'; '.join(compat.reasons)})")
    t2 = time.perf_counter()
    _run_episodes(report, episodes, lambda i: inproc.run_combined_episode(bench, skill, i, seed), say)
    report.eval_s = time.perf_counter() - t2
    return report


def _run_episodes(
    report: EvalReport, episodes: int, run_one: Callable[[int], Any], say: Callable[[str], None]
) -> None:
    """Run episode 0..N-1, collect results, count successes and failures by reason."""
    failures: Counter[str] = Counter()
    for i in range(episodes):
        r = run_one(i)
        report.results.append(r)
        if r.success:
            report.successes += 1
        else:
            failures[r.reason] += 1
        say(
            f"  episode {i + 1}/{episodes}: {'success' if r.success else 'FAILED'} — {r.detail} "
            f"({r.seconds:.1f} s)"
        )
    report.failures = dict(failures)


def format_report(rep: EvalReport) -> str:
    lines = [
        f"{rep.skill} ({rep.task}): {rep.successes}/{rep.episodes} successful "
        f"= {100 * rep.success_rate:.0f} % with {rep.demos} demonstrations "
        f"(seed {rep.seed}, perception {'on' if rep.perception else 'off'})",
    ]
    if rep.failures:
        lines.append("failures: " + ", ".join(f"{k}: {v}" for k, v in sorted(rep.failures.items())))
    lines.append(f"time: teach {rep.teach_s:.0f} s, train {rep.train_s:.1f} s, evaluate {rep.eval_s:.0f} s")
    return "\n".join(lines)


def report_json(rep: EvalReport) -> str:
    return json.dumps(rep.to_json())
