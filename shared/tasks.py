"""The task registry: what a teaching task *is*, one YAML file per task under ``tasks/``.

Why one file per task: the task's name, the skill it teaches, the description its schema is made
from, its objects and their roles, the scene sampler's ranges, how the simulated teacher
demonstrates it and how success is judged used to live in six modules; adding a task meant
editing all of them. Now the teacher (``services.sim.teacher``), the demo's main job, eval and
the robot service read a :class:`TaskSpec`, and a new task is one file (docs/tasks.md).

- :class:`TaskSpec` — the validated file (pydantic; unknown keys are errors, so a typo is caught).
- :func:`load_task` — one file; :class:`TaskError` names the file and the field on bad input.
- :class:`TaskRegistry` — the tasks of a folder (:meth:`TaskRegistry.from_folder`).
- :func:`tasks_folder` — the one resolver of that folder: an explicit path, else
  ``$SKILLWEAVE_TASKS``, else ``tasks/`` in the repository.
- :func:`registry` — the registry of :func:`tasks_folder`, cached per folder.

Numbers in the files are SI (m, s) except angles, which are degrees (``*_deg``).
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from shared import objects as catalogue
from shared.config import ENV_TASKS, REPO_TASKS, tasks_dir
from shared.judge import PREDICATES, Predicate, parse_predicate

#: built-in scene samplers (``scene: {sampler: NAME}``), in services.sim.scenes
BUILTIN_SAMPLERS = ("uniform", "side_grasp_pour", "ring_unit")
#: how a held object gets into the gripper before a demonstration (services.sim.scenes)
BUILTIN_HELD_STARTS = ("ring_pick",)
#: measurements the simulated caller makes after a run for ``fact`` predicates (services.sim.scenes)
BUILTIN_MEASUREMENTS = ("ring_contacts",)
#: the human-like variations a generic waypoint may take (services.sim.task_paths.Variation)
VARIATIONS = ("approach_height", "grasp_height", "place_offset", "bulge", "yaw", "carry_turn", "tilt")
#: the skill engine's scripted stand-ins a task may name (``synthetic: NAME``), in services.skills.synthetic
SYNTHETIC_GENERATORS = ("place", "pour", "insert")
#: the judge sets a task declares; ``eval`` and ``live`` default to ``demonstration``
JUDGE_SETS = ("demonstration", "eval", "live")


class TaskError(ValueError):
    """A task file is unreadable or invalid, or a task is not in the registry."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Roles(_Strict):
    """The objects of a task and what each is for."""

    #: the task frames the skill is learned relative to, in order (shared.objects.task_frame)
    frames: tuple[str, ...] = Field(min_length=1)
    #: the object already in the gripper when a demonstration starts (not a frame, not on the table)
    held: str | None = None
    #: further objects the simulated world holds (clutter), neither frames nor held
    world: tuple[str, ...] = ()

    @model_validator(mode="after")
    def _known(self) -> Roles:
        names = [*self.frames, *([self.held] if self.held else []), *self.world]
        unknown = [n for n in names if n not in catalogue.CATALOGUE]
        if unknown:
            raise ValueError(
                f"unknown object(s) {unknown}; the catalogue holds {', '.join(catalogue.CATALOGUE)}"
            )
        if len(set(names)) != len(names):
            raise ValueError(f"an object has two roles: {names}")
        return self


class SceneSpec(_Strict):
    """How the simulated teacher lays out a scene: a built-in sampler and its ranges."""

    sampler: str = "uniform"
    #: m, where ``uniform`` puts the objects (world.random_scene)
    x: tuple[float, float] = (0.42, 0.68)
    y: tuple[float, float] = (-0.3, 0.3)
    #: sampler-specific ranges (m, rad as the sampler documents)
    params: dict[str, Any] = Field(default_factory=dict)
    #: built-in start for the held object (``ring_pick``) and its ranges
    held_start: str | None = None
    held_params: dict[str, Any] = Field(default_factory=dict)

    @field_validator("sampler")
    @classmethod
    def _sampler(cls, v: str) -> str:
        if v not in BUILTIN_SAMPLERS:
            raise ValueError(f"unknown sampler {v!r}; known: {', '.join(BUILTIN_SAMPLERS)}")
        return v

    @field_validator("held_start")
    @classmethod
    def _held(cls, v: str | None) -> str | None:
        if v is not None and v not in BUILTIN_HELD_STARTS:
            raise ValueError(f"unknown held_start {v!r}; known: {', '.join(BUILTIN_HELD_STARTS)}")
        return v


#: variations whose factor may be a 3-vector (m along the offset's axes) instead of a number (up)
VECTOR_VARIATIONS = ("approach_height", "grasp_height")
Vec3 = tuple[float, float, float]


class ReferencePoint(_Strict):
    """A point of the ``at`` object other than its origin or top: exactly one of ``size`` (fractions
    of its size along its x, y, z from its frame origin: ``[0, 0.5, 0.62]`` is on its +y face, 62 %
    up) or ``point`` (m in its frame, turned by its yaw: a seat, a slot)."""

    size: Vec3 | None = None
    point: Vec3 | None = None

    @model_validator(mode="after")
    def _one(self) -> ReferencePoint:
        if (self.size is None) == (self.point is None):
            raise ValueError("a reference point is either {size: [fx, fy, fz]} or {point: [x, y, z]}")
        return self


class HeightSpec(_Strict):
    """A height expression: the waypoint's z before ``offset`` and the variations.

    ``from`` the table top (``table``), an object's frame origin, an earlier waypoint's height (its
    ``name``) or, left out, the reference point's; plus ``heights`` (object: factor × its height in
    the catalogue: "over the can with the box held" adds the can's); plus ``grip`` (an earlier
    waypoint's ``name``: how far above its object's origin the hand was there, the depth of a grasp
    then carried, so the held object's bottom keeps its place relative to the hand)."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    from_: str | None = Field(None, alias="from")
    heights: dict[str, float] = Field(default_factory=dict)
    grip: str | None = None


class TiltSpec(_Strict):
    """A turn of the hand's orientation about a horizontal (or any) axis, after its orientation is
    chosen: ``axis`` in the yaw-turned axes of ``yaw_of`` (``[0, -1, 0]``: its −y), ``deg`` plus the
    ``tilt`` variation × its factor (a pour's 100–120°)."""

    axis: Vec3
    deg: float = 0.0

    @field_validator("axis")
    @classmethod
    def _unit(cls, v: Vec3) -> Vec3:
        n = sum(x * x for x in v) ** 0.5
        if abs(n - 1.0) > 1e-9:
            raise ValueError(f"tilt axis {list(v)} must be a unit vector (length {n:.4g})")
        return v


class WaypointSpec(_Strict):
    """One waypoint of the generic path vocabulary (services.sim.task_paths.plan_generic)."""

    #: a name later waypoints refer to (``at``, ``z.from``, ``z.grip``)
    name: str | None = Field(None, pattern=r"^[a-z][a-z0-9_]*$")
    #: the object whose pose at the start the waypoint is relative to, ``start`` (the hand's start
    #: pose) or an earlier waypoint's ``name`` (its pose)
    at: str
    #: ``origin`` (the object's frame origin, its bottom centre), ``top`` (+ its height) or a point
    #: of the object (:class:`ReferencePoint`)
    reference: Literal["origin", "top"] | ReferencePoint = "origin"
    #: the height, when it is not the reference's (:class:`HeightSpec`)
    z: HeightSpec | None = None
    #: m added to the reference point, along the world axes or the object's yaw-turned axes
    offset: Vec3 = (0.0, 0.0, 0.0)
    axes: Literal["world", "object"] = "world"
    #: top_down: gripper down, fingers across the object (its yaw folded to [0, π)); down: gripper
    #: down, fingers along the object's x (not folded); side: horizontal gripper pointing along
    #: ``approach_deg`` from the object's x axis; keep: the previous waypoint's; start: the hand's
    #: start orientation; same: the orientation of the pose ``at`` names (start or a waypoint)
    orientation: Literal["top_down", "down", "side", "keep", "start", "same"] = "keep"
    #: the object whose yaw the orientation and ``tilt`` follow (default: ``at``)
    yaw_of: str | None = None
    #: which yaw of an object the waypoint uses: its pose's, or its task frame's (canonical for
    #: symmetric objects: of a box's two equal-looking faces always the same one)
    frame: Literal["pose", "task"] = "pose"
    yaw_deg: float = 0.0
    approach_deg: float = 0.0
    tilt: TiltSpec | None = None
    duration: float = Field(gt=0.0)
    gripper: Literal["open", "close"] | None = None
    settle: bool = False
    dwell: float = Field(0.0, ge=0.0)
    #: which variations apply, with a factor (a list means factor 1 each); the height variations
    #: may take a 3-vector of factors along the offset's axes (``[0, 0.3, 0]``: sideways)
    vary: dict[str, float | Vec3] = Field(default_factory=dict)

    @field_validator("vary", mode="before")
    @classmethod
    def _vary(cls, v: Any) -> Any:
        if isinstance(v, list):
            v = dict.fromkeys(v, 1.0)
        if isinstance(v, dict):
            unknown = [k for k in v if k not in VARIATIONS]
            if unknown:
                raise ValueError(f"unknown variation(s) {unknown}; known: {', '.join(VARIATIONS)}")
            vector = [k for k, f in v.items() if isinstance(f, list | tuple) and k not in VECTOR_VARIATIONS]
            if vector:
                raise ValueError(f"{vector}: only {', '.join(VECTOR_VARIATIONS)} take a 3-vector of factors")
        return v


class PathSpec(_Strict):
    """How the simulated teacher demonstrates the task: waypoints in the path vocabulary."""

    waypoints: tuple[WaypointSpec, ...] = Field(min_length=1)

    @property
    def anchor_objects(self) -> tuple[str, ...]:
        """The objects the waypoints are relative to, in order of first use: what ``at`` names
        that is neither ``start`` nor an earlier waypoint's ``name``."""
        named = {w.name for w in self.waypoints if w.name}
        return tuple(dict.fromkeys(w.at for w in self.waypoints if w.at != "start" and w.at not in named))


class TaskSpec(_Strict):
    """One teaching task, as its file declares it (docs/tasks.md)."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)

    name: str = Field(pattern=r"^[a-z][a-z0-9_]*$")
    #: the skill it teaches (SkillGraspAndPlace...)
    skill: str = Field(pattern=r"^Skill[A-Za-z0-9]+$")
    #: the description a person gives; the skill's schema is generated from it
    description: str = Field(min_length=1)
    #: schema fields (one per task frame, in order): name -> what it is
    fields: dict[str, str] = Field(min_length=1)
    demonstrations: int = Field(4, ge=1, le=50)
    objects: Roles
    scene: SceneSpec = SceneSpec()
    #: the layout eval lays out (services.sim.layouts); None: the teacher's scene sampler
    eval_layout: str | None = None
    #: how the simulated teacher demonstrates it; None for a task taught by a person
    #: (``skillweave teach``): it has no scripted demonstration (the teacher refuses it)
    path: PathSpec | None = None
    #: built-in measurements the simulated caller makes for ``fact`` predicates
    measure: tuple[str, ...] = ()
    #: the skill engine's scripted demonstrations of this task's shape (``skillweave skills synth``)
    synthetic: str | None = None
    #: judge sets: ``demonstration`` (the teacher), ``eval``, ``live`` (the demo's main job); empty
    #: for a task nobody said how to judge (``skillweave teach`` without ``--judge``): it trains
    #: and runs, but eval and the teacher refuse it (:meth:`judge_set` names why)
    success: dict[str, tuple[Predicate, ...]] = Field(default_factory=dict)

    @field_validator("success", mode="before")
    @classmethod
    def _success(cls, v: Any) -> Any:
        if v is None or v == {}:
            return {}
        if not isinstance(v, dict) or "demonstration" not in v:
            raise ValueError("needs a 'demonstration' predicate list (and optionally 'eval', 'live')")
        unknown = [k for k in v if k not in JUDGE_SETS]
        if unknown:
            raise ValueError(f"unknown judge set(s) {unknown}; known: {', '.join(JUDGE_SETS)}")
        out = {}
        for key, preds in v.items():
            if not isinstance(preds, list) or not preds:
                raise ValueError(f"{key}: a non-empty list of predicates")
            out[key] = tuple(
                p if not isinstance(p, dict) else _predicate(p, f"{key}[{i}]") for i, p in enumerate(preds)
            )
        return out

    @field_validator("synthetic")
    @classmethod
    def _synthetic(cls, v: str | None) -> str | None:
        if v is not None and v not in SYNTHETIC_GENERATORS:
            raise ValueError(f"unknown synthetic generator {v!r}; known: {', '.join(SYNTHETIC_GENERATORS)}")
        return v

    @field_validator("measure")
    @classmethod
    def _measure(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        unknown = [m for m in v if m not in BUILTIN_MEASUREMENTS]
        if unknown:
            raise ValueError(f"unknown measurement(s) {unknown}; known: {', '.join(BUILTIN_MEASUREMENTS)}")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> TaskSpec:
        if len(self.fields) != len(self.objects.frames):
            raise ValueError(
                f"fields: {len(self.fields)} schema fields for {len(self.objects.frames)} task frames "
                f"{list(self.objects.frames)} (one field per frame, in order)"
            )
        known = set(self.task_objects) | set(self.objects.world)
        for key, preds in self.success.items():
            for i, p in enumerate(preds):
                stray = [n for n in p.objects() if n.split("/")[0] not in known]
                if stray:
                    raise ValueError(f"success.{key}[{i}] ({p.kind}): {stray} not among the task's objects")
        if self.path is not None:
            _check_path(self.path.waypoints, known)
        return self

    # -- derived ---------------------------------------------------------------------------
    @property
    def frames(self) -> tuple[str, ...]:
        """The task frames in order (what TP-KMP learns relative to)."""
        return self.objects.frames

    @property
    def task_objects(self) -> tuple[str, ...]:
        """The objects a demonstration works with: the held one first, then the frames."""
        return ((self.objects.held,) if self.objects.held else ()) + self.objects.frames

    @property
    def world_objects(self) -> tuple[str, ...]:
        """The objects the simulated world of this task is built with."""
        return self.task_objects + self.objects.world

    def judge_set(self, which: str = "demonstration") -> tuple[Predicate, ...]:
        """The predicates of judge set ``which`` (``eval``/``live`` fall back to ``demonstration``)."""
        if which not in JUDGE_SETS:
            raise TaskError(f"unknown judge set {which!r}; known: {', '.join(JUDGE_SETS)}")
        if not self.success:
            raise TaskError(
                f"task {self.name} has no success predicates (its file says no 'success:'), so it "
                "cannot be judged; add them to its file (docs/tasks.md, the judge's vocabulary)"
            )
        return self.success.get(which, self.success["demonstration"])

    def schema_fields(self) -> list[tuple[str, str]]:
        return list(self.fields.items())


def _check_path(steps: tuple[WaypointSpec, ...], objects: set[str]) -> None:
    """Every name a waypoint uses is a task object, ``start`` or an earlier waypoint's name."""
    named: dict[str, str] = {}  # waypoint name -> its ``at``
    for i, w in enumerate(steps):
        where = f"path.waypoints[{i}]"

        def need(key: str, value: str, kinds: str, ok: bool, where: str = where) -> None:
            if not ok:
                raise ValueError(f"{where}.{key}: {value!r} is not {kinds}")

        anchors = "among the task's objects, 'start' or an earlier waypoint's name"
        need("at", w.at, anchors, w.at in objects or w.at == "start" or w.at in named)
        on_object = w.at in objects
        if w.reference != "origin" and not on_object:
            raise ValueError(f"{where}.reference: a point of an object; 'at' is the pose {w.at!r}")
        if w.orientation == "same" and on_object:
            raise ValueError(
                f"{where}.orientation: 'same' takes the orientation of a pose ('start' or a waypoint)"
            )
        if w.yaw_of is not None:
            need("yaw_of", w.yaw_of, "among the task's objects", w.yaw_of in objects)
        if w.z is not None:
            if w.z.from_ is not None:
                need(
                    "z.from",
                    w.z.from_,
                    "'table', one of the task's objects or an earlier waypoint's name",
                    w.z.from_ in ("table", *objects, *named) and w.z.from_ != "start",
                )
            for n in w.z.heights:
                need("z.heights", n, "among the task's objects", n in objects)
            if w.z.grip is not None:
                need(
                    "z.grip",
                    w.z.grip,
                    "an earlier waypoint's name at an object",
                    named.get(w.z.grip) in objects,
                )
        if w.name is not None:
            if w.name in named or w.name in objects or w.name in ("start", "table"):
                raise ValueError(
                    f"{where}.name: {w.name!r} is taken (an object, 'start', 'table' or an earlier name)"
                )
            named[w.name] = w.at


def _predicate(raw: dict[str, Any], where: str) -> Predicate:
    try:
        return parse_predicate(raw)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def read_yaml(path: str | Path) -> Any:
    """A task or path file's YAML content; :class:`TaskError` names the file when it cannot be
    read or is not YAML."""
    p = Path(path)
    try:
        return yaml.safe_load(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise TaskError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise TaskError(f"{p}: not valid YAML: {exc}") from None


def load_task(path: str | Path) -> TaskSpec:
    """Read and validate one task file; :class:`TaskError` names the file and the field."""
    return parse_task(read_yaml(path), Path(path))


def parse_task(raw: Any, path: Path) -> TaskSpec:
    """Validate a task file's content ``raw`` as the file ``path`` (its name must be the stem)."""
    p = path
    if not isinstance(raw, dict):
        raise TaskError(f"{p}: a task file is a mapping (name: ..., skill: ...), got {type(raw).__name__}")
    try:
        spec = TaskSpec.model_validate(raw)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(x) for x in e['loc']) or '(top level)'}: {e['msg'].removeprefix('Value error, ')}"
            for e in exc.errors()
        )
        raise TaskError(f"{p}: {problems}") from None
    if spec.name != p.stem:
        raise TaskError(f"{p}: name: {spec.name!r} differs from the file name {p.stem!r}")
    return spec


class TaskRegistry:
    """The tasks of one folder, by name."""

    def __init__(self, tasks: dict[str, TaskSpec], folder: Path | None = None) -> None:
        self.tasks = dict(tasks)
        self.folder = folder

    @classmethod
    def from_folder(cls, folder: str | Path | None = None) -> TaskRegistry:
        """Every ``*.yaml`` of ``folder`` (default :func:`tasks_folder`); errors name the file."""
        f = tasks_folder(folder)
        if not f.is_dir():
            raise TaskError(f"{f}: no such task folder (set --tasks or ${ENV_TASKS})")
        tasks: dict[str, TaskSpec] = {}
        skills: dict[str, str] = {}
        for path in sorted(f.glob("*.yaml")):
            spec = load_task(path)
            if spec.skill in skills:
                raise TaskError(f"{path}: skill {spec.skill} is already taught by {skills[spec.skill]}")
            tasks[spec.name] = spec
            skills[spec.skill] = spec.name
        if not tasks:
            raise TaskError(f"{f}: no task files (*.yaml) in it")
        return cls(tasks, f)

    def names(self) -> tuple[str, ...]:
        return tuple(self.tasks)

    def __contains__(self, name: object) -> bool:
        return name in self.tasks

    def get(self, name: str) -> TaskSpec:
        """The task ``name``; :class:`TaskError` ("unknown teaching task") lists the known ones."""
        try:
            return self.tasks[name]
        except KeyError:
            raise TaskError(
                f"unknown teaching task {name!r}; known: {', '.join(self.tasks)}"
                + (f" (from {self.folder})" if self.folder else "")
            ) from None

    def by_skill(self, skill: str) -> TaskSpec | None:
        return next((t for t in self.tasks.values() if t.skill == skill), None)


def tasks_folder(explicit: str | Path | None = None) -> Path:
    """The task folder: ``explicit``, else ``$SKILLWEAVE_TASKS``, else ``tasks/`` in the repository
    (:func:`shared.config.tasks_dir`, where every variable is read)."""
    return tasks_dir(explicit)


@lru_cache(maxsize=8)
def _cached(folder: str, stamp: tuple[tuple[str, int, int], ...]) -> TaskRegistry:
    return TaskRegistry.from_folder(folder)


def _stamp(folder: Path) -> tuple[tuple[str, int, int], ...]:
    """What the folder's task files are now (name, mtime_ns, size): a new or changed file is read."""
    out = []
    for p in sorted(folder.glob("*.yaml")):
        try:
            st = p.stat()
        except OSError:
            continue
        out.append((p.name, st.st_mtime_ns, st.st_size))
    return tuple(out)


def registry(folder: str | Path | None = None) -> TaskRegistry:
    """The registry of :func:`tasks_folder`, read again when a task file appears or changes, so a
    task ``skillweave teach`` just wrote is known at once to every running service (a few stat
    calls per lookup; the files are parsed once per state of the folder)."""
    f = tasks_folder(folder).resolve()
    return _cached(str(f), _stamp(f))


def task_file_text(data: dict[str, Any]) -> str:
    """A task file's YAML for ``data`` (a mapping in the file format), in the file's key order."""
    order = [
        "name",
        "skill",
        "description",
        "fields",
        "demonstrations",
        "objects",
        "scene",
        "eval_layout",
        "path",
        "measure",
        "synthetic",
        "success",
    ]
    ordered = {k: data[k] for k in order if k in data} | {k: v for k, v in data.items() if k not in order}
    return yaml.dump(ordered, Dumper=_TaskDumper, sort_keys=False, allow_unicode=True, width=100)


def _leaf(v: Any) -> bool:
    """A value written on one line: a scalar, or a list or mapping of scalars (one level deep)."""
    if isinstance(v, list | tuple):
        return all(not isinstance(x, dict | list | tuple) for x in v)
    if isinstance(v, dict):
        return all(
            not isinstance(x, dict) and (not isinstance(x, list | tuple) or _leaf(x)) for x in v.values()
        )
    return True


class _TaskDumper(yaml.SafeDumper):
    """The repository's task-file style: a waypoint or predicate on a line (``{at: bowl, ...}``),
    lists of names and numbers inline (``[0, 0, 0.03]``)."""

    def represent_list(self, data: Any) -> yaml.SequenceNode:
        return self.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=_leaf(data))

    def represent_dict(self, data: Any) -> yaml.MappingNode:
        # short strings only: a description or a field's sentence stays on lines of its own
        inline = (
            len(data) > 1
            and _leaf(data)
            and all(not isinstance(v, str) or len(v) < 40 for v in data.values())
        )
        return self.represent_mapping("tag:yaml.org,2002:map", data, flow_style=inline)


_TaskDumper.add_representer(list, _TaskDumper.represent_list)
_TaskDumper.add_representer(tuple, _TaskDumper.represent_list)
_TaskDumper.add_representer(dict, _TaskDumper.represent_dict)


def write_task(folder: str | Path, data: dict[str, Any], header: str = "") -> TaskSpec:
    """Write ``data`` as ``folder/<name>.yaml`` and return it as the registry reads it.

    The file is checked by :func:`load_task` before it replaces anything (written next to its
    place, then renamed), so a task that would not load never lands in the registry."""
    f = Path(folder)
    target = f / f"{data.get('name', '')}.yaml"
    text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + task_file_text(data)
    spec = parse_task(yaml.safe_load(text), target)  # what the registry will read, checked first
    f.mkdir(parents=True, exist_ok=True)
    tmp = f / f".{target.stem}.tmp"  # not *.yaml: the registry never reads it half-written
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, target)
    return spec


def get_task(name: str, folder: str | Path | None = None) -> TaskSpec:
    """Shorthand: ``registry(folder).get(name)``."""
    return registry(folder).get(name)


def use_tasks_folder(folder: str | Path | None) -> None:
    """Make ``folder`` the task folder of this process and its children (the ``--tasks`` flag)."""
    if folder:
        f = Path(folder).expanduser().resolve()
        TaskRegistry.from_folder(f)  # fail here, with the file and field, not in a child process
        os.environ[ENV_TASKS] = str(f)


__all__ = [
    "ENV_TASKS",
    "REPO_TASKS",
    "PREDICATES",
    "PathSpec",
    "Roles",
    "SceneSpec",
    "TaskError",
    "TaskRegistry",
    "TaskSpec",
    "WaypointSpec",
    "get_task",
    "load_task",
    "parse_task",
    "registry",
    "tasks_folder",
    "task_file_text",
    "use_tasks_folder",
    "write_task",
]
