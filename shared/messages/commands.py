"""The verbs' requests and replies (and streamed messages) of each service: robot, perception,
skills, agent, recorder."""

from __future__ import annotations

import uuid
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, Field, model_validator

from .base import (
    MAX_FRAMES,
    MAX_MESSAGE_BYTES,
    MAX_OBJECTS,
    MAX_REASON,
    MAX_TEXT,
    MAX_YAML,
    ArraySpec,
    KiB,
    Message,
    MiB,
    NamedFrame,
    PoseArray,
    Reply,
    SceneObject,
    ToolCall,
    bus_model_config,
)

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


#: s after the last :class:`GuideRequest` that the robot's hand lets go (a dead-man lease)
GUIDE_LEASE_S = 0.1

Wrench6 = Annotated[np.ndarray, ArraySpec("float64", (6,))]


class GuideRequest(Message):
    """A person's hand on the end-effector in teaching mode (``robot/guide``), streamed ≥ 20 Hz.

    Exactly one of ``wrench`` (``[Fx, Fy, Fz]`` N at the end-effector, ``[τx, τy, τz]`` Nm) or
    ``twist`` (``[vx, vy, vz]`` m/s, ``[ωx, ωy, ωz]`` rad/s: the hand moves so, and the robot's
    force-limited PD hand pushes the arm to follow), in ``frame``: ``base`` (the robot base
    frame, the default) or ``ee`` (the end-effector's own axes, as it is now). The arm's motion
    is its physics' response to the push, never a written pose. The robot caps the push at a
    person's (40 N, 6 Nm, 0.4 m/s, 1.2 rad/s) and lets go when no request arrives for
    :data:`GUIDE_LEASE_S` of wall time."""

    TYPE: ClassVar[str] = "GuideRequest"
    wrench: Wrench6 | None = None
    twist: Wrench6 | None = None
    frame: Literal["base", "ee"] = "base"

    @model_validator(mode="after")
    def _one(self) -> GuideRequest:
        if (self.wrench is None) == (self.twist is None):
            raise ValueError("give either 'wrench' or 'twist', not both or neither")
        return self


class GuideReply(Reply):
    """The robot took the push: it holds for ``lease_s``; ``limited`` when it was cut to a
    person's limits (force, torque, speed)."""

    TYPE: ClassVar[str] = "GuideReply"
    lease_s: float = GUIDE_LEASE_S
    limited: bool = False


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
    #: a teaching scene of this task instead (its file's scene sampler, as the simulated teacher
    #: lays it out; ``layout`` is then unused), for the ``index``-th demonstration of a series:
    #: ``robot/teach run`` with the same task, seed and index then demonstrates in it
    task: str | None = Field(default=None, max_length=MAX_REASON)
    index: int = Field(default=0, ge=0, le=10_000)
    #: these catalogue objects instead (``layout`` and ``task`` then unused): upright at random in
    #: the reachable area, every yaw, the rest parked — what a person does between demonstrations
    #: of a task that has no file yet (``skillweave teach --scatter``)
    objects: list[Annotated[str, Field(max_length=64)]] = Field(default_factory=list, max_length=8)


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


class HiddenRegion(BaseModel):
    """A part of the table the camera cannot see (base frame x, y on the table plane, metres)."""

    model_config = bus_model_config()
    lo: tuple[float, float]  # min corner of its bounding box
    hi: tuple[float, float]  # max corner
    centre: tuple[float, float]  # centroid of its area
    area: float = Field(ge=0.0)  # m²
    #: what hides it: "robot" (no depth return, or higher than any object), "object" (behind one)
    by: list[Literal["robot", "object"]] = Field(default_factory=list, max_length=2)


class HiddenTable(BaseModel):
    """What of the table the camera could not see in this capture (``services/perception/occlusion.py``)."""

    model_config = bus_model_config()
    #: hidden share of the workspace's table area in the image
    fraction: float = Field(ge=0.0, le=1.0)
    regions: list[HiddenRegion] = Field(default_factory=list, max_length=16)


class Scene(Message):
    TYPE: ClassVar[str] = "Scene"
    stamp: float
    objects: list[SceneObject] = Field(default_factory=list, max_length=MAX_OBJECTS)
    camera_pose: PoseArray | None = None
    image_id: str | None = None
    #: the table the camera could not see (None: not measured, e.g. a scene from the simulator)
    hidden: HiddenTable | None = None


class CaptureRequest(Message):
    TYPE: ClassVar[str] = "CaptureRequest"
    include_image: bool = False


class SceneReply(Reply):
    TYPE: ClassVar[str] = "SceneReply"
    MAX_BYTES: ClassVar[int] = 32 * MiB  # may carry the image
    scene: Scene | None = None
    image: CameraImage | None = None


class TeachRequest(Message):
    """A demonstration verb. ``start`` (hand-guided) and ``run`` (the simulated teacher, in
    simulation) record the scene at the demonstration's start as the caller hands it in
    ``scene``: whoever orchestrates teaching captures it (perception, or the simulator's ground
    truth), the robot never asks for one. Without a scene the robot records its backend's true
    object poses (simulation only), flagged ``ground_truth``.

    ``run`` with a scene demonstrates once, in the scene as it is laid out now (the caller laid it
    out with ``robot/sim_layout`` naming the task, seed and ``index``); without one it lays out a
    new scene for each of ``demos`` demonstrations itself. ``index`` is the how-manieth
    demonstration of a series the first one is (its random draws are ``[seed, index]``)."""

    TYPE: ClassVar[str] = "TeachRequest"
    verb: Literal["run", "start", "pause", "resume", "stop", "cancel", "gripper_open", "gripper_close"]
    task: str | None = None  # grasp_and_place | grasp_and_pour | insert_ring
    demos: int = Field(default=1, ge=1, le=20)
    seed: int = 0
    index: int = Field(default=0, ge=0, le=10_000)
    scene: Scene | None = None
    scene_source: Literal["perception", "ground_truth"] = "perception"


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
    #: the frames themselves; empty: the skill engine takes them from ``scene`` (the task's
    #: objects there, :mod:`services.skills.scene_frames`), as for a recorded demonstration
    frames: list[NamedFrame] = Field(default_factory=list, max_length=MAX_FRAMES)
    episode_id: str | None = None
    task: str | None = None
    scene: Scene | None = None  # the scene at the demonstration's start

    @classmethod
    def of_recording(cls, d: Any) -> DemonstrationData:
        """What training needs of a recorded demonstration (a ``DemonstrationRecorded``): its
        samples, its frames if it carries any, its task and the scene at its start."""
        return cls(
            t=d.t,
            pose=d.pose,
            gripper=d.gripper,
            frames=d.frames,
            episode_id=d.episode_id,
            task=d.task,
            scene=d.scene,
        )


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
    #: run the plan a dry run of this session previewed (its records' ``plan_id``): exactly its
    #: trajectories, no new prediction; refused when stale (services/agent/plans.py)
    plan: str | None = Field(default=None, max_length=64)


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
