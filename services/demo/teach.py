"""``skillweave teach NAME --describe "..."``: a new task without code (thesis 4.2.2).

A person names a task, says in a sentence what it is and demonstrates it a few times; the rest
follows from what was recorded:

1. **Each demonstration** starts from the scene as it is then: perception's capture (or, with
   ``--no-perception`` or when perception does not answer, the simulator's ground truth), handed
   to the robot with ``robot/teach start`` (the robot records it, :mod:`services.robot.teaching`).
   The person then guides the floating arm through ``robot/guide`` — the keyboard by default, or
   with ``--path PATH.yaml`` a scripted hand (a path in the task registry's waypoint format,
   :mod:`services.sim.guide_path`), never the built-in teacher — and the recording ends with
   ``robot/teach stop``. In simulation ``--scatter a,b`` lays the named objects out anew before
   each demonstration (what the person would do by hand between demonstrations).
2. **Frames**: every object detected at the first demonstration's start (as the thesis: the
   TP-KMP weighs the relevant ones), or only those named with ``--objects``; matched across
   demonstrations by catalogue class. A demonstration whose scene lacks one is refused before it
   is demonstrated, naming the demonstration and the object.
3. **The task file** is written to the task folder (``--tasks``, ``$SKILLWEAVE_TASKS``, else
   ``tasks/``) — name, skill, description, one field per frame (:func:`fields_from_description`:
   which object is moved and which is the target, from where the description mentions them),
   ``objects.frames`` (so the skill engine, :mod:`services.skills.scene_frames`, is told by the
   file which objects are frames, also for "every detected object") and, only when the person
   says how (``--judge inside``/``on``), ``success``; the scripted path is kept as the task's
   ``path`` so the simulated teacher can demonstrate it again. It is checked by
   :mod:`shared.tasks` before it lands.
4. **Training** through ``skills/train`` (the skills service derives each demonstration's frames
   from its start scene with the task file's frames), and the **schema** offline from the
   description and the fields (:func:`services.agent.schema_gen.schema_from_description`, as the
   demo's train step). The agent asks the skill engine for its skills at every request, so the
   new skill is one of its tools at once.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shared import objects as catalogue

if TYPE_CHECKING:
    from shared.bus import Bus
    from shared.command_configs import TeachTaskConfig
    from shared.messages import DemonstrationRecorded, Scene

#: what ``--judge`` may say, and the predicates it becomes (moved object, target)
JUDGES = ("inside", "on")
#: words before an object's mention that make it where the moved object goes
TARGET_PREPOSITIONS = (
    "into",
    "in",
    "onto",
    "on top of",
    "on",
    "inside",
    "beside",
    "next to",
    "behind",
    "in front of",
    "over",
    "to",
)
_SKIP = {"the", "a", "an", "this", "that", "my", "your"}


class TeachTaskError(RuntimeError):
    """A new task cannot be taught as asked (the message says why and what to do)."""


class GuideFailed(TeachTaskError):
    """The guiding broke off mid-demonstration (the robot did not answer a push in time): the
    demonstration was cancelled and can be done again."""


#: tries of one demonstration whose guiding broke off (a loaded machine can miss a push's reply)
DEMO_ATTEMPTS = 3


# -- the schema's fields from the description -------------------------------------------------


def _phrases(name: str) -> list[str]:
    obj = catalogue.get(name)
    out = {name.replace("_", " "), obj.category, *obj.synonyms}
    return sorted((p.lower() for p in out if p), key=len, reverse=True)


def mentions(description: str, objects: Sequence[str]) -> dict[str, tuple[int, int]]:
    """Where the description mentions each object (character span of the longest phrase of its
    catalogue words first, so "meat can" is the meat can and the "can" of "coffee can" the coffee
    can); objects it does not mention are absent."""
    text = description.lower()
    taken: list[tuple[int, int]] = []
    found: dict[str, tuple[int, int]] = {}
    cands = sorted(((p, o) for o in objects for p in _phrases(o)), key=lambda x: len(x[0]), reverse=True)
    for phrase, obj in cands:
        for m in re.finditer(rf"(?<![a-z0-9]){re.escape(phrase)}(?![a-z0-9])", text):
            span = (m.start(), m.end())
            if any(span[0] < e and s < span[1] for s, e in taken):
                continue
            taken.append(span)
            if obj not in found or span[0] < found[obj][0]:
                found[obj] = span
            break
    return found


def _preposition(text: str, start: int) -> str | None:
    before = [w for w in re.findall(r"[a-z]+", text[:start].lower())]
    while before and before[-1] in _SKIP:
        before.pop()
    tail = " ".join(before[-3:])
    for prep in TARGET_PREPOSITIONS:
        if tail == prep or tail.endswith(" " + prep):
            return prep
    return None


def _the(name: str) -> str:
    return "the " + name.replace("_", " ")


def fields_from_description(description: str, objects: Sequence[str]) -> list[tuple[str, str, str]]:
    """(field, its description, the object it was in the demonstrations), one per frame, in frame
    order: the first object the description mentions is the one moved (``object_to_<verb>``),
    one mentioned after a preposition ("into the bowl", "on the can", "beside the box") is
    where it goes (``target_object``), any other is context the motion is learned relative to
    (``<class>_object``). The words are chosen so that the agent's role rules
    (``services.agent.planner.roles``) read them as moved and target."""
    text = description.strip()
    spans = mentions(text, objects)
    verb = next((w for w in re.findall(r"[a-z]+", text.lower()) if w not in _SKIP), "move")
    order = sorted(spans, key=lambda o: spans[o][0])
    moved = order[0] if order else None
    targets = [o for o in order[1:] if _preposition(text, spans[o][0]) is not None] or order[1:2]
    out: list[tuple[str, str, str]] = []
    n_target = 0
    for o in objects:
        if o == moved:
            name = f"object_to_{verb}" if verb.isalpha() else "object_to_move"
            desc = f"The detected object that is grasped and moved (in the demonstrations {_the(o)})."
        elif o in targets:
            n_target += 1
            prep = _preposition(text, spans[o][0]) or "to"
            name = "target_object" if n_target == 1 else f"target_object_{n_target}"
            desc = (
                f"Where the moved object goes: the detected object it is put {prep} "
                f"(in the demonstrations {_the(o)})."
            )
        else:
            name = f"{o}_object"
            desc = (
                f"A detected object the motion is learned relative to, not named by the task "
                f"(in the demonstrations {_the(o)})."
            )
        out.append((name, desc, o))
    return _as_the_agent_reads(description, out)


def _as_the_agent_reads(description: str, fields: list[tuple[str, str, str]]) -> list[tuple[str, str, str]]:
    """A moved field the agent's role rules would read as a target (``object_to_place``: "place"
    is a target word there) is called ``object_to_move``."""
    from services.agent.grounding import Grounder
    from services.agent.planner.roles import field_roles
    from services.agent.schema_gen import schema_from_description

    schema = schema_from_description("SkillCheck", description, [(f, d) for f, d, _ in fields])
    roles = {r.name: r.role for r in field_roles(schema, Grounder([]))}
    return [
        ("object_to_move" if f.startswith("object_to_") and roles.get(f) != "moved" else f, d, o)
        for f, d, o in fields
    ]


def moved_and_target(fields: Sequence[tuple[str, str, str]]) -> tuple[str, str]:
    """The objects of the moved field and of the (first) target field (else the first and last)."""
    moved = next((o for f, _, o in fields if f.startswith("object_to_")), fields[0][2])
    target = next((o for f, _, o in fields if f.startswith("target_object")), fields[-1][2])
    return moved, target


def skill_name(task: str) -> str:
    """``put_spam_in_bowl`` -> ``SkillPutSpamInBowl``."""
    return "Skill" + "".join(w.capitalize() for w in re.split(r"[_\W]+", task) if w)


def judge_predicates(kind: str, moved: str, target: str) -> list[dict[str, Any]]:
    """The task file's ``success.demonstration`` for ``--judge kind`` (the judge's vocabulary)."""
    if kind == "inside":
        return [{"inside": {"object": moved, "container": target}}]
    if kind == "on":
        return [
            {"resting_on": {"object": moved, "support": target, "max_dz": 0.015, "max_dxy": 0.04}},
            {"upright": {"object": moved, "max_deg": 15.0}},
        ]
    raise TeachTaskError(f"--judge {kind!r}: known: {', '.join(JUDGES)}")


# -- demonstrations -------------------------------------------------------------------------------


@dataclass
class Taught:
    """What one ``skillweave teach`` made."""

    task: str
    skill: str
    file: Path
    frames: tuple[str, ...]
    fields: list[tuple[str, str, str]]
    demos: list[Any] = field(default_factory=list)
    trained: dict[str, Any] = field(default_factory=dict)


def frames_of_first_scene(scene: Scene, wanted: Sequence[str] | None) -> tuple[str, ...]:
    """The frames: ``wanted`` as given, else every detected catalogue class of ``scene`` (once
    each, in the scene's order; declared fixtures too, since they are where things go)."""
    if wanted:
        return tuple(wanted)
    classes = [str(o.object_class) for o in scene.objects if str(o.object_class) in catalogue.CATALOGUE]
    return tuple(dict.fromkeys(classes))


def check_scene(k: int, scene: Scene | None, frames: Sequence[str]) -> None:
    """Refuse demonstration ``k`` (1-based) when its scene lacks a frame's class."""
    from services.skills.scene_frames import pick_objects

    objs = list(scene.objects) if scene is not None else []
    missing = [f for f in frames if f not in pick_objects([f], objs)]
    if missing:
        held = ", ".join(sorted(str(o.name) for o in objs)) or "nothing"
        raise TeachTaskError(
            f"demonstration {k}: its scene has no {', '.join(missing)} (it holds {held}); every "
            "demonstration needs each frame object on the table (or name fewer with --objects)"
        )


class Recordings:
    """The robot's ``DemonstrationRecorded`` events of one task, as they arrive."""

    def __init__(self, bus: Bus, task: str) -> None:
        from shared.messages import DemonstrationRecorded, Event

        self.task = task
        self._got: list[DemonstrationRecorded] = []
        self._cond = threading.Condition()

        def on(ev: Any) -> None:
            if isinstance(ev, DemonstrationRecorded) and ev.task == task:
                with self._cond:
                    self._got.append(ev)
                    self._cond.notify_all()

        self._sub = bus.subscribe(bus.keys.events_all, Event, on)

    def count(self) -> int:
        with self._cond:
            return len(self._got)

    def wait(self, n: int, timeout: float) -> DemonstrationRecorded:
        """The ``n``-th recording (1-based), waiting up to ``timeout`` s."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while len(self._got) < n:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TeachTaskError(f"no recording of demonstration {n} within {timeout:.0f} s")
                self._cond.wait(left)
            return self._got[n - 1]

    def all(self) -> list[DemonstrationRecorded]:
        with self._cond:
            return list(self._got)

    def close(self) -> None:
        self._sub.close()


def _poses(scene: Scene) -> dict[str, np.ndarray]:
    return {str(o.name): np.asarray(o.pose, float) for o in scene.objects}


def sim_truth(bus: Bus) -> Scene | None:
    """The simulator's true object poses now (None on a real robot)."""
    from shared.bus import BusError
    from shared.messages import Empty, Scene, SimSceneReply

    try:
        reply = bus.get(bus.keys.robot_scene, Empty(), SimSceneReply, timeout=5.0)
    except BusError:
        return None
    return Scene(stamp=time.time(), objects=list(reply.objects))


def scatter(bus: Bus, objects: Sequence[str], seed: int) -> None:
    """Simulation: lay ``objects`` out anew (``robot/sim_layout objects``)."""
    from shared.bus import BusError
    from shared.messages import SimLayoutRequest, SimSceneReply

    try:
        bus.get(
            bus.keys.robot_sim_layout,
            SimLayoutRequest(objects=list(objects), seed=seed),
            SimSceneReply,
            timeout=30.0,
        )
    except BusError as exc:
        raise TeachTaskError(f"--scatter: the simulator did not lay out {list(objects)}: {exc}") from None
    time.sleep(0.3)  # the perception copy of the world syncs from the robot's state stream


def guide_along_path(
    bus: Bus,
    path_file: Path,
    task: str,
    scene: Scene,
    source: str,
    seed: int,
    rate: float,
    out: Callable[[str], Any],
) -> None:
    """One demonstration by the scripted hand of ``path_file`` through ``robot/guide``: start the
    recording with ``scene``, follow the path planned from its poses, stop."""
    from services.robot.guide_client import GuideClient, GuideError
    from services.sim.guide_path import PathFileError, PathFollower, load_path
    from services.sim.task_paths import Variation
    from shared.bus import BusError
    from shared.messages import Reply, TeachRequest

    try:
        gp = load_path(path_file, task)
    except PathFileError as exc:
        raise TeachTaskError(str(exc)) from None
    poses: dict[str, np.ndarray] = {}
    for o in scene.objects:  # by class (the first of each), and by name
        poses.setdefault(str(o.object_class), np.asarray(o.pose, float))
        poses.setdefault(str(o.name), np.asarray(o.pose, float))
    client = GuideClient(bus)
    try:
        start = np.asarray(client.state().ee_pose, float)
        variation = Variation.draw(np.random.default_rng(seed))
        try:
            waypoints = gp.plan(poses, start, variation)
        except (KeyError, ValueError) as exc:
            raise TeachTaskError(f"cannot plan {path_file} in this scene: {exc}") from None
        src: Any = source
        try:
            bus.get(
                bus.keys.robot_teach,
                TeachRequest(verb="start", task=task, scene=scene, scene_source=src),
                Reply,
                timeout=10.0,
            )
        except BusError as exc:
            raise TeachTaskError(f"the robot did not start the demonstration: {exc}") from None
        try:
            outcome = PathFollower(client, rate).follow(waypoints, variation.speed, variation.timing)
        except BaseException as exc:
            try:
                client.teach("cancel")  # a half demonstration is no demonstration
                client.mode("hold")
            except GuideError:
                pass
            if isinstance(exc, GuideError):
                raise GuideFailed(str(exc)) from None
            raise
        client.teach("stop")
        out(
            f"  guided {outcome.duration:.1f} s, {outcome.pushes} pushes on robot/guide, tracking RMS "
            f"{outcome.tracking_rms * 1000:.1f} mm"
            + ("" if outcome.completed else f"; not settled: {'; '.join(outcome.unsettled)}")
        )
    except GuideError as exc:
        raise TeachTaskError(str(exc)) from None
    finally:
        client.close()


def guide_by_keyboard(bus: Bus, task: str, rate: float, speed_scale: float) -> None:
    """The person demonstrates with the keyboard (``b`` begins, ``e`` ends a demonstration,
    ``q`` returns); :mod:`services.robot.guide_keys`."""
    import os
    import sys

    from services.robot.guide_client import GuideClient
    from services.robot.guide_keys import run_keyboard

    if not os.isatty(sys.stdin.fileno()):
        raise TeachTaskError("keyboard guiding needs a terminal; for scripts use --path PATH.yaml")
    client = GuideClient(bus)
    try:
        run_keyboard(client, task, rate, speed_scale)
    finally:
        client.close()


def path_waypoints(path_file: Path, frames: Sequence[str]) -> dict[str, Any] | None:
    """The scripted path's ``path:`` for the task file, when its waypoints use only the frames."""
    from pydantic import ValidationError

    from shared.tasks import PathSpec, read_yaml

    raw = read_yaml(path_file)
    path = raw.get("path") if isinstance(raw, dict) else None
    if not isinstance(path, dict) or "waypoints" not in path:
        return None
    try:
        anchors = PathSpec.model_validate(path).anchor_objects
    except ValidationError:
        return None
    if not set(anchors) <= set(frames):
        return None
    return {"waypoints": path["waypoints"]}


def teach_task(bus: Bus, conf: TeachTaskConfig, out: Callable[[str], Any] = print) -> Taught:
    """Demonstrate, write, train (see the module docstring); returns what was made."""
    from services.agent.schema_gen import schema_from_description
    from services.robot.teach_client import capture_scene
    from shared.bus import BusError
    from shared.judge import judge, parse_predicate
    from shared.messages import DataReply, DemonstrationData, SchemaGenerated, TrainRequest
    from shared.tasks import TaskError, registry, tasks_folder, write_task

    name, description = conf.name, (conf.describe or "").strip()
    if not re.fullmatch(r"[a-z][a-z0-9_]*", name or ""):
        raise TeachTaskError(f"task name {name!r}: lower case letters, digits and _ (e.g. put_in_bowl)")
    if not description:
        raise TeachTaskError('--describe "what the task is" is needed (its schema is made from it)')
    wanted = tuple(o.strip() for o in (conf.objects or "").split(",") if o.strip())
    scattered = tuple(o.strip() for o in (conf.scatter or "").split(",") if o.strip())
    unknown = [o for o in (*wanted, *scattered) if o not in catalogue.CATALOGUE]
    if unknown:
        raise TeachTaskError(
            f"unknown object(s) {unknown}; the catalogue holds {', '.join(catalogue.CATALOGUE)}"
        )
    if conf.judge is not None and conf.judge not in JUDGES:
        raise TeachTaskError(f"--judge {conf.judge!r}: known: {', '.join(JUDGES)}")
    if conf.judge is not None and len(wanted) < 2:
        raise TeachTaskError("--judge needs --objects naming the moved object and the target")
    if conf.path is not None and not Path(conf.path).is_file():
        raise TeachTaskError(f"--path {conf.path}: no such file")
    folder = tasks_folder(conf.tasks)
    if conf.path is not None and Path(conf.path).resolve().parent == folder.resolve():
        raise TeachTaskError(
            f"--path {conf.path}: keep the path file outside the task folder {folder} "
            "(every *.yaml there is a task)"
        )
    skill = skill_name(name)
    try:
        reg = registry(folder)
        clash = reg.by_skill(skill)
        if name in reg and not conf.overwrite:
            raise TeachTaskError(f"{folder}: task {name} exists already (--overwrite replaces it)")
        if clash is not None and clash.name != name:
            raise TeachTaskError(f"skill {skill} is taught by task {clash.name} already; choose another name")
    except TaskError:
        pass  # an empty or new folder
    if not bus.wait_alive("robot", timeout=10.0):
        raise TeachTaskError("no robot on the bus (is `skillweave up` or `skillweave robot` running?)")

    recs = Recordings(bus, name)
    frames: tuple[str, ...] = wanted
    # in simulation, with --judge: each demonstration judged as eval will judge the skill
    judged = (
        tuple(
            parse_predicate(p)
            for p in judge_predicates(
                conf.judge, *moved_and_target(fields_from_description(description, wanted))
            )
        )
        if conf.judge is not None
        else None
    )
    verdicts: list[bool] = []
    try:
        if conf.path is None:
            out(f"guide {conf.demos} demonstrations of {name} with the keyboard (b, e, q)")
            guide_by_keyboard(bus, name, conf.rate, conf.speed_scale)
            demos = recs.all()
            if not demos:
                raise TeachTaskError("no demonstration was recorded")
            first = demos[0].scene
            if first is None:
                raise TeachTaskError("the first demonstration recorded no scene, so its frames are unknown")
            frames = frames_of_first_scene(first, wanted)
            for k, d in enumerate(demos, 1):
                check_scene(k, d.scene, frames)
        else:
            for k in range(1, conf.demos + 1):
                seed = conf.seed * 100 + k
                if scattered:
                    scatter(bus, scattered, seed)
                truth_before = sim_truth(bus)
                scene, source = capture_scene(bus, truth_before, not conf.no_perception)
                if scene is None or not scene.objects:
                    raise TeachTaskError(f"demonstration {k}: no scene (no perception and no simulator)")
                if k == 1:
                    frames = frames_of_first_scene(scene, wanted)
                    out(f"frames: {', '.join(frames)} ({'named' if wanted else 'every object detected'})")
                check_scene(k, scene, frames)
                out(f"demonstration {k}/{conf.demos} of {name} ({source}, {len(scene.objects)} objects)")
                for attempt in range(1, DEMO_ATTEMPTS + 1):
                    try:
                        guide_along_path(bus, Path(conf.path), name, scene, source, seed, conf.rate, out)
                        break
                    except GuideFailed as exc:  # as a person would: that one again, same scene
                        if attempt == DEMO_ATTEMPTS:
                            raise TeachTaskError(f"demonstration {k}: {exc} ({attempt} tries)") from None
                        out(f"  demonstration {k} cancelled ({exc}); again")
                        time.sleep(1.0)
                recs.wait(k, timeout=30.0)
                if judged is not None and truth_before is not None:
                    time.sleep(0.8)  # at rest
                    after = sim_truth(bus)
                    if after is not None:
                        v = judge(judged, _poses(after), _poses(truth_before))
                        out(f"  judged by the physics: {'ok' if v.ok else 'NOT done'} ({v.detail})")
                        verdicts.append(v.ok)
            demos = recs.all()
    finally:
        recs.close()

    fields = fields_from_description(description, frames)
    data: dict[str, Any] = {
        "name": name,
        "skill": skill,
        "description": description,
        "fields": {f: d for f, d, _ in fields},
        "demonstrations": len(demos),
        "objects": {"frames": list(frames)},
    }
    if conf.path is not None:
        kept = path_waypoints(Path(conf.path), frames)
        if kept is not None:
            data["path"] = kept
    if conf.judge is not None:
        data["success"] = {"demonstration": judge_predicates(conf.judge, *moved_and_target(fields))}
    header = (
        f"{name}: taught by `skillweave teach` from {len(demos)} guided demonstrations "
        f"({time.strftime('%Y-%m-%d %H:%M')}).\nThe file format: docs/tasks.md."
    )
    try:
        spec = write_task(folder, data, header)
    except TaskError as exc:
        raise TeachTaskError(str(exc)) from None
    out(f"wrote {folder / (name + '.yaml')} (fields: {', '.join(f for f, _, _ in fields)})")

    schema = schema_from_description(skill, spec.description, spec.schema_fields())
    bus.emit(SchemaGenerated(skill=skill, schema_yaml=schema.to_yaml(), attempts=1, backend="offline"))
    payload = [DemonstrationData.of_recording(d) for d in demos]
    try:
        reply = bus.get(
            bus.keys.skills_train,
            TrainRequest(name=skill, demos=payload, schema_yaml=schema.to_yaml(), hyper={"overwrite": 1}),
            DataReply,
            timeout=conf.timeout,
        )
    except BusError as exc:
        hint = (
            " (does the skills service read the same task folder? --tasks / $SKILLWEAVE_TASKS)"
            if "unknown teaching task" in str(exc)
            else ""
        )
        raise TeachTaskError(f"training {skill} failed: {exc}{hint}") from None
    out(f"trained {skill} from {reply.data.get('n_demos')} demonstrations; the agent has it as a tool now")
    if scattered:  # simulation: a fresh table to try it on
        scatter(bus, scattered, conf.seed * 100 + 99)
        out(f'a new scene is laid out; try: skillweave say "{description}"')
    return Taught(name, skill, folder / f"{name}.yaml", frames, fields, demos, dict(reply.data))
