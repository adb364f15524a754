"""The events of the event log (what the recorder keeps), and each service's status and health."""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import Field

from .base import (
    MAX_FRAMES,
    MAX_OBJECTS,
    MAX_REASON,
    MAX_TEXT,
    MAX_YAML,
    ArraySpec,
    Event,
    KiB,
    Message,
    MiB,
    NamedFrame,
    Reply,
    SceneObject,
    ToolCall,
)
from .commands import (
    Scene,
    Trajectory,
)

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
    #: the task frames in object order, as robots recorded them before the skill engine took over
    #: that rule; empty now: the skill engine derives them from ``scene`` when it trains
    #: (:mod:`services.skills.scene_frames`), and still reads them as they are where present
    frames: list[NamedFrame] = Field(default_factory=list, max_length=MAX_FRAMES)
    #: the scene at the demonstration's start (every object's pose, by name and class)
    scene: Scene | None = None
    scene_source: Literal["perception", "ground_truth"] = "ground_truth"


class GroundTruthScene(Event):
    """The simulator's true object poses at a moment worth judging (simulation only): after a
    scene was laid out and after each execution, so outcomes can be judged from the recordings
    by physics rather than by what any program believed it did."""

    TYPE: ClassVar[str] = "GroundTruthScene"
    #: "layout" | "teaching layout" | "execution finished" | "execution aborted"
    reason: str = Field(max_length=MAX_REASON)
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
