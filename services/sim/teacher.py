"""A simulated teacher: a hand that guides the floating arm through a task, as a person would.

What a task is comes from the task registry (``tasks/*.yaml``, :mod:`shared.tasks`): its objects
and their roles, the scene sampler, the path (waypoints in the path vocabulary,
:mod:`services.sim.task_paths`) and the success predicates (:mod:`shared.judge`).
This module ties them to the simulator: lay out a scene (:func:`random_task_scene`), plan the
path (:func:`plan_task`), guide the arm along it with the PD hand
(:class:`services.sim.hand.SimulatedTeacher`), watch the run and judge it from the physics
(:func:`judge_run`: the true object poses afterwards, the largest lift and tilt during the run,
contacts and the task's built-in measurements).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.robot.arm import RecordedDemonstration, Robot
from services.sim.driver import MuJoCoDriver
from services.sim.hand import TeachOutcome, Waypoint, teacher_for
from services.sim.scenes import HELD_STARTS, MEASUREMENTS, SAMPLERS
from services.sim.task_paths import Variation, plan_generic
from services.sim.world import World
from shared.judge import Predicate, Tracker, Verdict, contact_pairs, judge
from shared.tasks import TaskSpec, registry

FloatArray = NDArray[np.float64]


def task_spec(task: str | TaskSpec, tasks: str | Path | None = None) -> TaskSpec:
    """``task`` from the registry of ``tasks`` (default folder), or itself if already a spec."""
    return task if isinstance(task, TaskSpec) else registry(tasks).get(task)


def task_objects(task: str | TaskSpec, tasks: str | Path | None = None) -> tuple[str, ...]:
    """The objects a demonstration of ``task`` works with (held first, then the frames)."""
    return task_spec(task, tasks).task_objects


def plan_task(
    task: str | TaskSpec, scene: Mapping[str, FloatArray], start: ArrayLike, variation: Variation
) -> list[Waypoint]:
    """The teacher's waypoints for ``task`` in ``scene`` from the hand's ``start`` pose."""
    spec = task_spec(task)
    if spec.path is None:
        raise ValueError(f"task {spec.name!r} has no scripted path (a person taught it: skillweave teach)")
    held = spec.objects.held  # already in the gripper, not on the table
    missing = [n for n in spec.task_objects if n not in scene and n != held]
    if missing:
        raise ValueError(f"task {spec.name!r} needs {missing} in the scene, which holds {sorted(scene)}")
    return plan_generic(spec.path.waypoints, scene, np.asarray(start, float), variation)


@dataclass
class DemoRun:
    """A simulated demonstration and whether the task really happened in the physics."""

    demo: RecordedDemonstration
    outcome: TeachOutcome
    success: bool
    detail: str
    scene: dict[str, FloatArray]
    variation: Variation


def run_tracker(
    world: World, predicates: Sequence[Predicate], extra: Sequence[str] = ()
) -> tuple[Tracker, Callable[[], None]]:
    """A :class:`Tracker` of what ``predicates`` need, started from the world's true poses, and
    the per-cycle function that feeds it the simulator's state (frame, rotation, centre of mass)."""
    start = {n: world.object_pose(n) for n in world.object_names}
    tracker = Tracker.for_predicates(predicates, start, extra)
    bodies = [(n, world.model.body(n).id) for n in tracker.watched]
    data = world.data

    def feed() -> None:
        for n, b in bodies:
            tracker.observe(n, data.xpos[b], data.xmat[b].reshape(3, 3), data.xipos[b])

    return tracker, feed


def judge_run(
    world: World,
    spec: TaskSpec,
    scene: Mapping[str, FloatArray],
    tracker: Tracker | None = None,
    which: str = "demonstration",
    predicates: Sequence[Predicate] | None = None,
) -> Verdict:
    """Judge a run of ``spec`` by the physics: the true poses now, ``scene`` (the poses it started
    from) and ``tracker``; contacts and the task's measurements are measured here."""
    preds = tuple(predicates) if predicates is not None else spec.judge_set(which)
    final = {n: world.object_pose(n) for n in world.object_names}
    contacts = {(a, b): world.contacts_between(a, b) for a, b in contact_pairs(preds)}
    facts: dict[str, float] = {}
    for m in spec.measure:
        facts.update(MEASUREMENTS[m](world, spec, scene))
    return judge(preds, final, scene, tracker, contacts, facts)


def task_success(
    world: World,
    task: str | TaskSpec,
    scene: Mapping[str, FloatArray],
    tracker: Tracker | None = None,
    which: str = "demonstration",
) -> tuple[bool, str]:
    """``(ok, detail)`` of :func:`judge_run` (the physics is the referee)."""
    v = judge_run(world, task_spec(task), scene, tracker, which)
    return v.ok, v.detail


def random_task_scene(
    world: World,
    task: str | TaskSpec,
    rng: np.random.Generator,
    demo_index: int | None = None,
) -> dict[str, FloatArray]:
    """A random scene for ``task`` from its file's sampler (arm at home); ``demo_index`` is the
    how-manieth demonstration of a series (a pour is shown on both sides in turn)."""
    spec = task_spec(task)
    world.reset_arm()
    return SAMPLERS[spec.scene.sampler](world, spec, rng, demo_index)


def run_simulated_demonstration(
    world: World,
    driver: MuJoCoDriver,
    robot: Robot,
    task: str | TaskSpec,
    rng: np.random.Generator,
    scene: Mapping[str, FloatArray] | None = None,
    scene_ground_truth: bool = True,
    on_cycle: Callable[[Robot], None] | None = None,
) -> DemoRun:
    """Lay out a scene (unless given), teach one demonstration of ``task`` and judge it."""
    spec = task_spec(task)
    if scene is None:
        scene = random_task_scene(world, spec, rng)
    scene = {k: np.asarray(v, float) for k, v in scene.items()}
    if spec.scene.held_start is not None:
        HELD_STARTS[spec.scene.held_start](world, driver, robot, spec, scene, rng)
    variation = Variation.draw(rng)
    plan = plan_task(spec, scene, driver.state().ee_pose, variation)
    tracker, feed = run_tracker(world, spec.judge_set("demonstration"), extra=spec.task_objects[:1])

    def cycle(r: Robot) -> None:
        feed()
        if on_cycle is not None:
            on_cycle(r)

    previous = robot.on_cycle
    robot.on_cycle = cycle
    try:
        robot.start_demonstration(
            spec.name,
            scene,
            scene_ground_truth,
            metadata={"teacher": "simulated", "variation": variation.__dict__},
        )
        outcome = teacher_for(robot, driver).guide(plan, variation.speed, variation.timing)
        demo = robot.stop_demonstration()
        assert demo is not None
        robot.run_for(0.5)
    finally:
        robot.on_cycle = previous
    verdict = judge_run(world, spec, scene, tracker)
    demo.metadata.update(
        {
            "success": verdict.ok,
            "detail": verdict.detail,
            "tracking_rms": outcome.tracking_rms,
            "peak_force": outcome.peak_force,
        }
    )
    return DemoRun(demo, outcome, verdict.ok, verdict.detail, dict(scene), variation)


__all__ = [
    "DemoRun",
    "judge_run",
    "plan_task",
    "random_task_scene",
    "run_simulated_demonstration",
    "run_tracker",
    "task_objects",
    "task_spec",
    "task_success",
]
