"""Every message and event on the skillweave bus, in one module.

Each model subclasses :class:`Message`, carries a type name (``TYPE``) and a schema version
(``VERSION``), and registers itself in :data:`MESSAGE_TYPES` so the codec can decode any
envelope by its type. On the wire a message travels inside an :class:`Envelope`
(type, version, id, created time, source) as msgpack (see :mod:`shared.codec`).

numpy arrays are typed with :func:`Array` (dtype, shape with ``None`` wildcards, finite
check) so a NaN pose or a wrongly shaped joint vector is rejected at the boundary.
Floats reject NaN/inf unless a field says otherwise.

Adding a message: subclass :class:`Message` (or :class:`Event` for the event log), set
``TYPE`` and ``VERSION``; bump ``VERSION`` when a field changes meaning, and list old
versions the decoder still accepts in ``ACCEPTS``.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable
from typing import Annotated, Any, ClassVar, Literal, TypeAlias

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, GetCoreSchemaHandler, GetJsonSchemaHandler
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema, core_schema

# ---------------------------------------------------------------------------------------
# numpy arrays as pydantic fields
# ---------------------------------------------------------------------------------------

#: Upper bound on elements of one array field (a 640x480x3 image is 921,600).
MAX_ARRAY_ELEMENTS = 8_000_000

#: Largest encoded message of any type (64 MiB); each type has its own, smaller ``MAX_BYTES``.
MAX_MESSAGE_BYTES = 64 * 1024 * 1024

#: Size limits. Every string field is at most ``MAX_STR`` characters (long enough for any path)
#: unless it says otherwise; free text has its own limits below. Together with the list lengths
#: and each type's ``MAX_BYTES`` they bound what one message can make a receiver (and the
#: recorder, which keeps everything) hold.
MAX_STR = 4096
MAX_TEXT = 16_000  # a chat message, an error text
MAX_REASON = 4000  # why something stopped or was refused
MAX_YAML = 256 * 1024  # a skill schema
KiB, MiB = 1024, 1024 * 1024


Shape = tuple[int | None, ...]


def _array_validator(dtype: str, shape: Shape | None, finite: bool) -> Callable[[Any], np.ndarray]:
    np_dtype = np.dtype(dtype)

    def validate(value: Any) -> np.ndarray:
        # pydantic turns only ValueError (and AssertionError) into a ValidationError; numpy raises
        # OverflowError (a uint8 list holding -1), TypeError, MemoryError or RecursionError (a list
        # nested deeper than numpy can follow) on hostile input, and any of those escaping here
        # would escape the codec too and kill whatever thread was decoding.
        try:
            arr = _to_array(value, np_dtype)
        except ValueError:
            raise
        except Exception as exc:  # noqa: BLE001 - every conversion failure is a validation error
            raise ValueError(f"expected an array of {np_dtype}: {type(exc).__name__}: {exc}") from None
        if shape is not None:
            wrong = arr.ndim != len(shape) or any(
                s is not None and s != a for s, a in zip(shape, arr.shape, strict=False)
            )
            if wrong:
                want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
                raise ValueError(f"array of shape {arr.shape} where {want} is expected")
        if finite and np_dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise ValueError("array contains NaN or infinite values")
        return arr

    return validate


def _to_array(value: Any, np_dtype: np.dtype[Any]) -> np.ndarray:
    """``value`` (an ndarray, or nested lists as JSON or a hand-written sender gives) as an array
    of ``np_dtype``, refusing what would change values: floats into integers, integers out of the
    target's range (numpy would wrap -1 to 255 for an ndarray and raise OverflowError for a list),
    anything that is not a number."""
    if isinstance(value, np.ndarray):
        src = value
    else:
        if not isinstance(value, (list, tuple, int, float, bool, np.generic)):
            raise ValueError(f"expected an array of {np_dtype}, got {type(value).__name__}")
        src = np.asarray(value)  # dtype inferred: ints stay ints, so the range check below sees them
    if src.size > MAX_ARRAY_ELEMENTS:
        raise ValueError(f"array of {src.size} elements exceeds the limit {MAX_ARRAY_ELEMENTS}")
    if src.dtype == np_dtype:
        return src
    kind = src.dtype.kind
    if kind not in "biuf":
        raise ValueError(f"array of {src.dtype} where {np_dtype} is expected (elements must be numbers)")
    if np_dtype.kind in "iub":
        if kind == "f":
            raise ValueError(f"array of dtype {src.dtype} where {np_dtype} is expected")
        if src.size:
            lo, hi = (0, 1) if np_dtype.kind == "b" else (np.iinfo(np_dtype).min, np.iinfo(np_dtype).max)
            if int(src.min()) < lo or int(src.max()) > hi:
                raise ValueError(f"values {int(src.min())}..{int(src.max())} do not fit {np_dtype}")
    with np.errstate(over="ignore", invalid="ignore"):  # float64 -> float32 overflow: inf, caught as such
        return src.astype(np_dtype)


class ArraySpec:
    """pydantic metadata for a numpy-array field: ``q: Annotated[np.ndarray, ArraySpec("float64", (7,))]``.

    Lists are accepted and converted; JSON serialisation gives nested lists; msgpack keeps
    the raw bytes (the codec handles ``np.ndarray``). ``None`` in ``shape`` is a wildcard.
    """

    def __init__(
        self, dtype: str = "float64", shape: tuple[int | None, ...] | None = None, finite: bool = True
    ) -> None:
        self.dtype, self.shape, self.finite = dtype, shape, finite
        self._validate = _array_validator(dtype, shape, finite)

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> CoreSchema:
        return core_schema.no_info_plain_validator_function(
            self._validate,
            serialization=core_schema.plain_serializer_function_ser_schema(
                lambda a: a.tolist(), when_used="json"
            ),
        )

    def __get_pydantic_json_schema__(
        self, schema: CoreSchema, handler: GetJsonSchemaHandler
    ) -> JsonSchemaValue:
        return {"type": "array", "description": f"ndarray dtype={self.dtype} shape={self.shape}"}


def bus_model_config(**extra: Any) -> ConfigDict:
    """Config of every model on the bus: unknown fields, NaN/inf and over-long strings are errors."""
    conf = ConfigDict(
        extra="forbid", allow_inf_nan=False, arbitrary_types_allowed=True, str_max_length=MAX_STR
    )
    conf.update(extra)  # type: ignore[typeddict-item]
    return conf


def Array(dtype: str = "float64", shape: tuple[int | None, ...] | None = None, finite: bool = True) -> Any:
    """The same field type built at run time (for code that makes models dynamically)."""
    return Annotated[np.ndarray, ArraySpec(dtype, shape, finite)]


PoseArray: TypeAlias = Annotated[np.ndarray, ArraySpec("float64", (7,))]  # [x, y, z, qx, qy, qz, qw]

# ---------------------------------------------------------------------------------------
# Base classes and the registry
# ---------------------------------------------------------------------------------------

MESSAGE_TYPES: dict[str, type[Message]] = {}


class Message(BaseModel):
    """Base of every bus payload.

    ``MAX_BYTES`` is the largest encoded envelope of this type: :func:`shared.codec.encode`
    refuses to send a bigger one and :func:`shared.codec.decode` refuses to accept one, so one
    sender cannot make every receiver (and the recorder) hold megabytes of chat text. Types that
    carry bulk data (images, trajectories, demonstrations, episode reads) raise it.
    """

    model_config = bus_model_config(frozen=False)

    TYPE: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1
    #: Older versions the decoder still accepts for this type.
    ACCEPTS: ClassVar[tuple[int, ...]] = ()
    #: Largest encoded message (envelope included) of this type, bytes.
    MAX_BYTES: ClassVar[int] = 1 * MiB

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        if not 0 < cls.MAX_BYTES <= MAX_MESSAGE_BYTES:
            raise TypeError(f"{cls.__name__}.MAX_BYTES must be in 1..{MAX_MESSAGE_BYTES}")
        name = cls.__dict__.get("TYPE") or ""
        if name:
            if name in MESSAGE_TYPES and MESSAGE_TYPES[name] is not cls:
                raise TypeError(f"message type {name!r} registered twice")
            MESSAGE_TYPES[name] = cls


class Event(Message):
    """A fact for the event log; published on ``Keys.event(TYPE)``."""


class Envelope(BaseModel):
    """What travels on the wire around every payload.

    Strict: the version must be an integer (not ``"1"``, not ``True``), the type and id strings,
    ``created`` a finite number. A lax envelope would let two senders mean different things by
    the same bytes, and the recorder would keep the ambiguity forever.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

    type: str = Field(min_length=1, max_length=128)
    version: int = Field(ge=0, le=2**31 - 1)
    id: str = Field(default_factory=lambda: uuid.uuid4().hex, max_length=256)
    created: float = Field(default_factory=time.time)  # unix seconds at the sender
    source: str = Field(default="", max_length=256)
    payload: dict[str, Any]


class Reply(Message):
    """Every queryable answers with a Reply (or a subclass): ``{ok, error, ...}``."""

    TYPE: ClassVar[str] = "Reply"
    ok: bool = True
    error: str | None = Field(default=None, max_length=MAX_TEXT)


class Empty(Message):
    """A request with no arguments."""

    TYPE: ClassVar[str] = "Empty"


# ---------------------------------------------------------------------------------------
# Shared pieces
# ---------------------------------------------------------------------------------------


#: A list of task frames (one per object of a skill) is at most this long.
MAX_FRAMES = 64
#: A scene holds at most this many objects.
MAX_OBJECTS = 1000


class NamedFrame(BaseModel):
    model_config = bus_model_config()
    name: str
    pose: PoseArray


class SceneObject(BaseModel):
    """One object as perception (or a declaration, or the simulator) reports it, in the base frame."""

    model_config = bus_model_config()
    name: str  # unique in the scene, e.g. "cracker_box" or "master_chef_can_2"
    object_class: str  # catalogue name (shared/objects.py) or "unknown"
    pose: PoseArray
    size: Annotated[np.ndarray, ArraySpec("float64", (3,))]  # bounding box extents (m) in the object frame
    confidence: float = Field(ge=0.0, le=1.0)
    symmetry: str = "none"  # "none" | "cylindrical" | ...
    source: Literal["detected", "declared", "ground_truth"] = "detected"
    yaw_known: bool = True  # False e.g. for a mug whose handle is hidden


class ToolCall(BaseModel):
    model_config = bus_model_config()
    name: str
    arguments: dict[str, Any] = Field(default_factory=dict, max_length=256)


# ---------------------------------------------------------------------------------------
# Robot
# ---------------------------------------------------------------------------------------

RobotMode = Literal["idle", "hold", "zero_gravity", "teach", "execute", "estop"]


class RobotState(Message):
    TYPE: ClassVar[str] = "RobotState"
    MAX_BYTES: ClassVar[int] = 64 * KiB
    t_sim: float  # simulated (or hardware) time, s
    q: Annotated[np.ndarray, ArraySpec("float64", (7,))]
    dq: Annotated[np.ndarray, ArraySpec("float64", (7,))]
    tau: Annotated[np.ndarray, ArraySpec("float64", (7,))]
    ee_pose: PoseArray
    gripper: float = Field(ge=0.0, le=1.0)  # opening: 0 closed, 1 open
    mode: RobotMode
    execution_id: str | None = None
    episode_id: str | None = None


class Trajectory(BaseModel):
    """Time-stamped end-effector targets in the base frame."""

    model_config = bus_model_config()
    t: Annotated[np.ndarray, ArraySpec("float64", (None,))]  # seconds from start, increasing
    pose: Annotated[np.ndarray, ArraySpec("float64", (None, 7))]
    gripper: Annotated[np.ndarray, ArraySpec("float64", (None,))]  # 0 closed .. 1 open
    position_cov: Annotated[np.ndarray, ArraySpec("float64", (None, 3, 3))] | None = None


class ExecuteRequest(Message):
    TYPE: ClassVar[str] = "ExecuteRequest"
    #: the robot refuses long or dense trajectories by its own limits (points, duration) too
    MAX_BYTES: ClassVar[int] = 16 * MiB
    trajectory: Trajectory
    execution_id: str = Field(default_factory=lambda: uuid.uuid4().hex)
    skill: str | None = None
    commander: str = "cli"  # service whose liveliness token the robot watches while moving
    episode: bool = True  # record the execution as an episode
    retime: bool = False  # slow down where the speed/acceleration limits are exceeded instead of rejecting
    #: s the caller waits for the reply (:meth:`shared.bus.Bus.get` fills it in): the robot never
    #: starts a motion after its caller was told the request timed out
    reply_timeout: float | None = Field(default=None, gt=0.0, le=600.0)


class ExecuteReply(Reply):
    TYPE: ClassVar[str] = "ExecuteReply"
    execution_id: str | None = None
    reasons: list[str] = Field(default_factory=list, max_length=256)


class ExecutionProgress(Message):
    TYPE: ClassVar[str] = "ExecutionProgress"
    execution_id: str
    fraction: float = Field(ge=0.0, le=1.0)
    tracking_error_mm: float
    t_sim: float


class ModeRequest(Message):
    TYPE: ClassVar[str] = "ModeRequest"
    mode: Literal["hold", "zero_gravity", "idle"]


class GripperRequest(Message):
    TYPE: ClassVar[str] = "GripperRequest"
    action: Literal["open", "close"]
    force: float = Field(default=20.0, gt=0.0, le=100.0)  # N


class StopRequest(Message):
    TYPE: ClassVar[str] = "StopRequest"
    MAX_BYTES: ClassVar[int] = 64 * KiB
    source: str = "cli"
    reason: str = Field(default="", max_length=MAX_REASON)


class TargetPose(Message):
    """One streamed end-effector target (teleoperation, servoing); the robot holds if none follows
    within 0.2 s of simulated time, or when the commander's liveliness token disappears."""

    TYPE: ClassVar[str] = "TargetPose"
    pose: PoseArray
    gripper: float | None = Field(default=None, ge=0.0, le=1.0)
    commander: str = "cli"


class TeachRequest(Message):
    TYPE: ClassVar[str] = "TeachRequest"
    verb: Literal["run", "start", "pause", "resume", "stop", "cancel", "gripper_open", "gripper_close"]
    task: str | None = None  # grasp_and_place | grasp_and_pour | insert_ring
    demos: int = Field(default=1, ge=1, le=20)
    seed: int = 0


class StateReply(Reply):
    TYPE: ClassVar[str] = "StateReply"
    state: RobotState | None = None


class SimSceneReply(Reply):
    """Ground-truth object poses from the simulator (simulation only)."""

    TYPE: ClassVar[str] = "SimSceneReply"
    objects: list[SceneObject] = Field(default_factory=list, max_length=MAX_OBJECTS)


class SimLayoutRequest(Message):
    """Lay out a new random scene in the simulator (simulation only; the demo and tests use it).

    ``layout`` names a scene family: ``box_cans`` (cracker box, coffee can, meat can),
    ``box_can`` (cracker box and coffee can), ``pour`` (box and coffee can laid out for
    grasp-and-pour: the box's grasped face free, the can beyond it), ``ring`` (bearing ring and
    the measurement unit), ``ring_in_gripper`` (the unit, the ring already held). Objects are placed
    upright at random inside the workspace with every yaw; the arm goes home first.
    """

    TYPE: ClassVar[str] = "SimLayoutRequest"
    layout: Literal["box_cans", "box_can", "pour", "ring", "ring_in_gripper"] = "box_cans"
    seed: int = 0


# ---------------------------------------------------------------------------------------
# Perception
# ---------------------------------------------------------------------------------------


class CameraImage(Message):
    TYPE: ClassVar[str] = "CameraImage"
    MAX_BYTES: ClassVar[int] = 32 * MiB  # 640x480 RGB-D is 2.1 MiB
    image_id: str = Field(default_factory=lambda: uuid.uuid4().hex)
    stamp: float
    rgb: Annotated[np.ndarray, ArraySpec("uint8", (None, None, 3))]
    # metres; 0 or NaN = no return
    depth: Annotated[np.ndarray, ArraySpec("float32", (None, None), finite=False)] | None = None
    intrinsics: Annotated[np.ndarray, ArraySpec("float64", (3, 3))]
    camera_pose: PoseArray  # camera (OpenCV convention) in the base frame


class Scene(Message):
    TYPE: ClassVar[str] = "Scene"
    stamp: float
    objects: list[SceneObject] = Field(default_factory=list, max_length=MAX_OBJECTS)
    camera_pose: PoseArray | None = None
    image_id: str | None = None


class CaptureRequest(Message):
    TYPE: ClassVar[str] = "CaptureRequest"
    include_image: bool = False


class SceneReply(Reply):
    TYPE: ClassVar[str] = "SceneReply"
    MAX_BYTES: ClassVar[int] = 32 * MiB  # may carry the image
    scene: Scene | None = None
    image: CameraImage | None = None


# ---------------------------------------------------------------------------------------
# Skills
# ---------------------------------------------------------------------------------------


class SkillInfo(BaseModel):
    model_config = bus_model_config(populate_by_name=True)
    name: str
    schema_: dict[str, Any] = Field(alias="schema")
    n_frames: int = Field(ge=0)
    combined_from: list[str] = Field(default_factory=list, max_length=MAX_FRAMES)
    created: str | None = None


class BrokenSkill(BaseModel):
    """A skill folder that does not load (truncated model, malformed YAML), and why."""

    model_config = bus_model_config()
    name: str
    error: str = Field(max_length=MAX_REASON)


class SkillListReply(Reply):
    TYPE: ClassVar[str] = "SkillListReply"
    MAX_BYTES: ClassVar[int] = 16 * MiB
    skills: list[SkillInfo] = Field(default_factory=list, max_length=100_000)
    #: skills in the library that cannot be used, with the reason (never offered as tools)
    broken: list[BrokenSkill] = Field(default_factory=list, max_length=100_000)


class RoleObject(BaseModel):
    """An object a skill acts on, named by the role it plays in that skill.

    ``role`` is a field of the skill's schema (``object_to_grasp``; ``self.object_to_grasp`` is
    accepted too): the skill engine matches objects to its frames by role, never by position,
    and turns the object's pose into the frame the skill was taught in (its task frame,
    :func:`shared.objects.task_frame`) itself, so no caller applies that rule."""

    model_config = bus_model_config()
    role: str
    #: the object as the scene names it (``master_chef_can_2``): reported with the plan
    name: str = ""
    #: catalogue class (:mod:`shared.objects`): the skill engine takes its task frame; any other
    #: value (``"unknown"``, ``""``) means ``pose`` is the frame itself
    object_class: str = ""
    pose: PoseArray  # the object's pose in the robot base frame, as perception reports it


class PredictRequest(Message):
    TYPE: ClassVar[str] = "PredictRequest"
    skill: str
    objects: list[RoleObject] = Field(max_length=MAX_FRAMES)  # one per role of the skill, any order
    n_points: int | None = Field(default=None, ge=2, le=20000)
    duration: float | None = Field(default=None, gt=0.0)  # seconds; default: the demonstrations' mean


class PredictReply(Reply):
    TYPE: ClassVar[str] = "PredictReply"
    MAX_BYTES: ClassVar[int] = 32 * MiB  # 20,000 points with a 9x9 covariance each: 17 MB
    trajectory: Trajectory | None = None
    mean: Annotated[np.ndarray, ArraySpec("float64", (None, None))] | None = None
    cov: Annotated[np.ndarray, ArraySpec("float64", (None, None, None))] | None = None


class DemonstrationData(BaseModel):
    model_config = bus_model_config()
    t: Annotated[np.ndarray, ArraySpec("float64", (None,))]
    pose: Annotated[np.ndarray, ArraySpec("float64", (None, 7))]
    gripper: Annotated[np.ndarray, ArraySpec("float64", (None,))] | None = None
    frames: list[NamedFrame] = Field(max_length=MAX_FRAMES)
    episode_id: str | None = None


class TrainRequest(Message):
    TYPE: ClassVar[str] = "TrainRequest"
    MAX_BYTES: ClassVar[int] = MAX_MESSAGE_BYTES  # demonstrations travel inside
    name: str
    demos: list[DemonstrationData] = Field(default_factory=list, max_length=10_000)
    # recording files/ids to train from instead
    episodes: list[str] = Field(default_factory=list, max_length=100_000)
    schema_yaml: str | None = Field(default=None, max_length=MAX_YAML)
    hyper: dict[str, float | int | str] = Field(default_factory=dict, max_length=256)


class CombineRequest(Message):
    TYPE: ClassVar[str] = "CombineRequest"
    sources: list[tuple[str, str]] = Field(max_length=MAX_FRAMES)  # (skill name, "self.field") in frame order
    name: str | None = None
    manipulate: Literal["auto", "on", "off"] = "auto"
    schema_yaml: str | None = Field(default=None, max_length=MAX_YAML)


class CompatRequest(Message):
    TYPE: ClassVar[str] = "CompatRequest"
    sources: list[tuple[str, str]] = Field(max_length=MAX_FRAMES)


class NameRequest(Message):
    """A request naming one thing (delete a skill, show a skill, read an episode...)."""

    TYPE: ClassVar[str] = "NameRequest"
    name: str


class DataReply(Reply):
    """A reply carrying a JSON-able document (skill report, compatibility analysis...)."""

    TYPE: ClassVar[str] = "DataReply"
    MAX_BYTES: ClassVar[int] = 16 * MiB
    data: dict[str, Any] = Field(default_factory=dict, max_length=100_000)


# ---------------------------------------------------------------------------------------
# Agent
# ---------------------------------------------------------------------------------------


class SayRequest(Message):
    TYPE: ClassVar[str] = "SayRequest"
    MAX_BYTES: ClassVar[int] = 64 * KiB
    text: str = Field(max_length=4000)
    dry_run: bool = False
    session: str = "default"
    wait: bool = True  # False: answer once the robot accepted a motion ("accepted, still running")


class SayReply(Reply):
    TYPE: ClassVar[str] = "SayReply"
    tool_calls: list[ToolCall] = Field(default_factory=list, max_length=256)
    messages: list[Annotated[str, Field(max_length=MAX_TEXT)]] = Field(default_factory=list, max_length=1000)
    executed: list[dict[str, Any]] = Field(default_factory=list, max_length=1000)
    #: what the turn came to ("motion", "clarification", "message", "failed", ...), the planner's
    #: attempts and the validation errors of the rejected ones: ``skillweave say --json`` prints them
    outcome: str = Field(default="message", max_length=64)
    attempts: int = Field(default=0, ge=0, le=1000)
    rejected: list[Annotated[str, Field(max_length=MAX_TEXT)]] = Field(default_factory=list, max_length=100)


class AgentMessage(Message):
    TYPE: ClassVar[str] = "AgentMessage"
    MAX_BYTES: ClassVar[int] = 64 * KiB
    role: Literal["user", "robot", "system"]
    text: str = Field(max_length=MAX_TEXT)
    session: str = "default"


# ---------------------------------------------------------------------------------------
# Recorder
# ---------------------------------------------------------------------------------------


class EpisodeInfo(BaseModel):
    model_config = bus_model_config()
    episode_id: str
    path: str
    kind: str
    task: str | None = None
    start: float | None = None
    end: float | None = None
    messages: int = Field(default=0, ge=0)
    complete: bool = True


class EpisodeListReply(Reply):
    TYPE: ClassVar[str] = "EpisodeListReply"
    MAX_BYTES: ClassVar[int] = 16 * MiB
    episodes: list[EpisodeInfo] = Field(default_factory=list, max_length=1_000_000)


class ReadEpisodeRequest(Message):
    TYPE: ClassVar[str] = "ReadEpisodeRequest"
    episode_id: str
    # message TYPE names to include; empty = all
    types: list[str] = Field(default_factory=list, max_length=1000)
    limit: int = Field(default=10000, ge=1, le=1_000_000)


class ReadEpisodeReply(Reply):
    TYPE: ClassVar[str] = "ReadEpisodeReply"
    MAX_BYTES: ClassVar[int] = MAX_MESSAGE_BYTES
    # {"key", "type", "log_time", "payload"}
    messages: list[dict[str, Any]] = Field(default_factory=list, max_length=1_000_000)
    truncated: bool = False


# ---------------------------------------------------------------------------------------
# Events (the event log)
# ---------------------------------------------------------------------------------------


class EpisodeStarted(Event):
    TYPE: ClassVar[str] = "EpisodeStarted"
    episode_id: str
    kind: Literal["demonstration", "execution", "evaluation"]
    task: str | None = None
    skill: str | None = None
    scene: Scene | None = None
    scene_source: Literal["perception", "ground_truth", "none"] = "none"


class EpisodeStopped(Event):
    TYPE: ClassVar[str] = "EpisodeStopped"
    episode_id: str
    #: ``interrupted``: written by the recorder when the episode's producer died mid-episode.
    outcome: Literal["completed", "cancelled", "aborted", "failed", "interrupted"]
    reason: str = Field(default="", max_length=MAX_REASON)


class DemonstrationRecorded(Event):
    """A whole demonstration, as training needs it; written into the demonstration's episode."""

    TYPE: ClassVar[str] = "DemonstrationRecorded"
    MAX_BYTES: ClassVar[int] = 16 * MiB  # 100,000 samples with joints: 13 MB
    episode_id: str
    task: str
    t: Annotated[np.ndarray, ArraySpec("float64", (None,))]
    pose: Annotated[np.ndarray, ArraySpec("float64", (None, 7))]
    gripper: Annotated[np.ndarray, ArraySpec("float64", (None,))]
    q: Annotated[np.ndarray, ArraySpec("float64", (None, 7))] | None = None
    frames: list[NamedFrame] = Field(max_length=MAX_FRAMES)  # in object order for the task
    scene: Scene | None = None
    scene_source: Literal["perception", "ground_truth"] = "ground_truth"


class GroundTruthScene(Event):
    """The simulator's true object poses at a moment worth judging (simulation only): after a
    scene was laid out and after each execution, so outcomes can be judged from the recordings
    by physics rather than by what any program believed it did."""

    TYPE: ClassVar[str] = "GroundTruthScene"
    reason: str = Field(max_length=MAX_REASON)  # "layout" | "execution finished" | "execution aborted"
    execution_id: str | None = None
    t_sim: float = 0.0
    objects: list[SceneObject] = Field(default_factory=list, max_length=MAX_OBJECTS)


class SkillTrained(Event):
    TYPE: ClassVar[str] = "SkillTrained"
    name: str
    n_demos: int = Field(ge=0)
    episodes: list[str] = Field(default_factory=list, max_length=100_000)
    hyper: dict[str, float | int | str] = Field(default_factory=dict, max_length=256)
    # the schema stored with it (lets a rebuild from the log reproduce it)
    schema_yaml: str | None = Field(default=None, max_length=MAX_YAML)


class SkillCombined(Event):
    TYPE: ClassVar[str] = "SkillCombined"
    name: str
    sources: list[tuple[str, str]] = Field(max_length=MAX_FRAMES)
    manipulated: bool
    schema_yaml: str | None = Field(default=None, max_length=MAX_YAML)


class SkillDeleted(Event):
    TYPE: ClassVar[str] = "SkillDeleted"
    name: str


class SchemaGenerated(Event):
    TYPE: ClassVar[str] = "SchemaGenerated"
    skill: str
    schema_yaml: str = Field(max_length=MAX_YAML)
    attempts: int = Field(ge=0)
    backend: str


class CommandReceived(Event):
    TYPE: ClassVar[str] = "CommandReceived"
    MAX_BYTES: ClassVar[int] = 64 * KiB
    text: str = Field(max_length=MAX_TEXT)
    session: str = "default"


class ToolCallMade(Event):
    TYPE: ClassVar[str] = "ToolCallMade"
    call: ToolCall
    attempt: int = Field(default=1, ge=0)
    valid: bool = True
    error: str | None = Field(default=None, max_length=MAX_TEXT)
    session: str = "default"


class PlanComputed(Event):
    TYPE: ClassVar[str] = "PlanComputed"
    MAX_BYTES: ClassVar[int] = 16 * MiB
    skill: str
    frames: list[NamedFrame] = Field(max_length=MAX_FRAMES)
    trajectory: Trajectory


class ExecutionStarted(Event):
    TYPE: ClassVar[str] = "ExecutionStarted"
    execution_id: str
    skill: str | None = None
    duration: float
    n_points: int = Field(ge=0)


class ExecutionFinished(Event):
    TYPE: ClassVar[str] = "ExecutionFinished"
    execution_id: str
    rms_error_mm: float
    max_error_mm: float
    duration: float


class ExecutionAborted(Event):
    TYPE: ClassVar[str] = "ExecutionAborted"
    execution_id: str
    reason: str = Field(max_length=MAX_REASON)


class ExecutionRejected(Event):
    TYPE: ClassVar[str] = "ExecutionRejected"
    execution_id: str
    reasons: list[str] = Field(max_length=256)


class EStopTriggered(Event):
    TYPE: ClassVar[str] = "EStopTriggered"
    MAX_BYTES: ClassVar[int] = 64 * KiB
    source: str
    reason: str = Field(default="", max_length=MAX_REASON)


class ErrorEvent(Event):
    """Something invalid arrived or failed; the process that saw it keeps running."""

    TYPE: ClassVar[str] = "ErrorEvent"
    MAX_BYTES: ClassVar[int] = 64 * KiB
    source: str  # the service that saw it
    key: str = ""
    kind: str  # e.g. "decode", "validation", "handler", "version", "oversized", "internal"
    error: str = Field(max_length=MAX_REASON)


class ServiceStatus(Message):
    """1 Hz counters of one process, and whether it is ready and all its worker threads live."""

    TYPE: ClassVar[str] = "ServiceStatus"
    MAX_BYTES: ClassVar[int] = 64 * KiB
    service: str
    uptime: float
    received: int = Field(default=0, ge=0)
    invalid: int = Field(default=0, ge=0)
    dropped: int = Field(default=0, ge=0)
    published: int = Field(default=0, ge=0)
    handler_errors: int = Field(default=0, ge=0)
    ready: bool = True
    healthy: bool = True  # False once a worker thread (subscriber, service loop) has died
    dead_workers: list[str] = Field(default_factory=list, max_length=256)


class HealthReply(Reply):
    """The answer of ``sw/<id>/<service>/health``, which every service's Bus serves.

    ``status.ready``: the service said it answers its verbs (perception: once a capture worked).
    ``status.healthy``: no worker thread died. ``skillweave health SERVICE`` passes when both hold.
    """

    TYPE: ClassVar[str] = "HealthReply"
    MAX_BYTES: ClassVar[int] = 64 * KiB
    status: ServiceStatus | None = None
