"""The one registry of Zenoh key expressions and of bus timeouts.

Every key is ``sw/<robot_id>/<service>/<topic>``. No other module spells a key string:
build them from :class:`Keys`. Timeouts (seconds) for every verb live in :data:`TIMEOUTS`.
"""

from __future__ import annotations

from dataclasses import dataclass

ROOT = "sw"

SERVICES = ("robot", "perception", "skills", "agent", "recorder", "viewer", "web", "cli")


@dataclass(frozen=True)
class Keys:
    """Key expressions for one robot id."""

    robot_id: str = "arm0"

    def key(self, service: str, topic: str) -> str:
        return f"{ROOT}/{self.robot_id}/{service}/{topic}"

    # -- everything ---------------------------------------------------------------------
    @property
    def all(self) -> str:
        """Everything published for this robot (what the recorder subscribes to)."""
        return f"{ROOT}/{self.robot_id}/**"

    # -- liveliness and status ----------------------------------------------------------
    def alive(self, service: str) -> str:
        return f"{ROOT}/{self.robot_id}/alive/{service}"

    @property
    def alive_all(self) -> str:
        return f"{ROOT}/{self.robot_id}/alive/*"

    def status(self, service: str) -> str:
        """1 Hz counters of received / invalid / dropped messages of one process."""
        return self.key(service, "status")

    def health(self, service: str) -> str:
        """Queryable every service's Bus serves (``Empty`` -> ``HealthReply``): whether it is
        ready (answers its verbs) and all its worker threads live; ``skillweave health`` asks it."""
        return self.key(service, "health")

    # -- events (the event log) ---------------------------------------------------------
    def event(self, event_type: str) -> str:
        return f"{ROOT}/{self.robot_id}/events/{event_type}"

    @property
    def events_all(self) -> str:
        return f"{ROOT}/{self.robot_id}/events/*"

    def foxglove(self, topic: str) -> str:
        """MCAP topic (not a bus key) of a Foxglove well-known-schema view, e.g. ``tf``."""
        return f"{ROOT}/{self.robot_id}/foxglove/{topic}"

    # -- robot ----------------------------------------------------------------------------
    @property
    def robot_state(self) -> str:
        return self.key("robot", "state")

    @property
    def robot_progress(self) -> str:
        return self.key("robot", "progress")

    @property
    def robot_mode(self) -> str:
        return self.key("robot", "mode")

    @property
    def robot_gripper(self) -> str:
        return self.key("robot", "gripper")

    @property
    def robot_execute(self) -> str:
        return self.key("robot", "execute")

    @property
    def robot_stop(self) -> str:
        return self.key("robot", "stop")

    @property
    def robot_estop(self) -> str:
        return self.key("robot", "estop")

    @property
    def robot_teach(self) -> str:
        return self.key("robot", "teach")

    @property
    def robot_guide(self) -> str:
        """Queryable: a person's push on the end-effector in teaching mode (GuideRequest), streamed."""
        return self.key("robot", "guide")

    @property
    def robot_home(self) -> str:
        return self.key("robot", "home")

    @property
    def robot_target(self) -> str:
        """Streamed end-effector targets (:class:`TargetPose`); the robot holds when they go stale."""
        return self.key("robot", "target")

    @property
    def robot_scene(self) -> str:
        """Queryable: the simulator's ground-truth object poses (simulation only)."""
        return self.key("robot", "sim_scene")

    @property
    def robot_sim_layout(self) -> str:
        """Queryable (simulation only): lay out a new random scene, arm at home (SimLayoutRequest)."""
        return self.key("robot", "sim_layout")

    # -- perception -----------------------------------------------------------------------
    @property
    def perception_scene(self) -> str:
        return self.key("perception", "scene")

    @property
    def perception_image(self) -> str:
        return self.key("perception", "image")

    @property
    def perception_capture(self) -> str:
        return self.key("perception", "capture")

    # -- skills ---------------------------------------------------------------------------
    @property
    def skills_list(self) -> str:
        return self.key("skills", "list")

    @property
    def skills_predict(self) -> str:
        return self.key("skills", "predict")

    @property
    def skills_train(self) -> str:
        return self.key("skills", "train")

    @property
    def skills_combine(self) -> str:
        return self.key("skills", "combine")

    @property
    def skills_delete(self) -> str:
        return self.key("skills", "delete")

    @property
    def skills_check_compat(self) -> str:
        return self.key("skills", "check_compat")

    # -- agent ----------------------------------------------------------------------------
    @property
    def agent_say(self) -> str:
        return self.key("agent", "say")

    @property
    def agent_messages(self) -> str:
        return self.key("agent", "messages")

    # -- recorder -------------------------------------------------------------------------
    @property
    def recorder_episodes(self) -> str:
        return self.key("recorder", "episodes")

    @property
    def recorder_read(self) -> str:
        return self.key("recorder", "read")


#: Seconds a caller waits for each verb before giving up with a clear error.
TIMEOUTS: dict[str, float] = {
    "default": 5.0,
    "robot.mode": 2.0,
    "robot.gripper": 5.0,
    # acceptance (checks + start; a long skill's IK check took 4+ s on a loaded 2-core box);
    # progress and result arrive as events. The robot never starts a request after this wait.
    "robot.execute": 15.0,
    "robot.stop": 1.0,
    "robot.estop": 1.0,
    "robot.teach": 10.0,
    # one push of a stream at ≥ 20 Hz: an answer later than the 0.1 s lease is no use
    "robot.guide": 0.5,
    "robot.home": 30.0,
    "robot.sim_layout": 30.0,
    "perception.capture": 10.0,
    "skills.list": 5.0,
    "skills.predict": 10.0,
    "skills.train": 120.0,
    "skills.combine": 60.0,
    "skills.delete": 5.0,
    "agent.say": 120.0,
    "recorder.episodes": 5.0,
    "recorder.read": 30.0,
}


#: What each key carries, by message TYPE name (``shared.messages``); the wire spec
#: ``spec/wire/v1/index.json`` (``skillweave bus spec``) is generated from these tables and the
#: models, and tests/shared/test_wire_spec.py checks them against the services' code. Names as
#: in :data:`TIMEOUTS`; ``*`` is every service (each Bus publishes its status and serves health);
#: events go on ``events/<TYPE>``, one key per :class:`~shared.messages.Event` type.
#:
#: ``TOPICS``: published on the key (subscribe to it).
TOPICS: dict[str, str] = {
    "robot.state": "RobotState",
    "robot.progress": "ExecutionProgress",
    "robot.target": "TargetPose",
    "perception.scene": "Scene",
    "perception.image": "CameraImage",
    "agent.messages": "AgentMessage",
    "*.status": "ServiceStatus",
}

#: ``VERBS``: a queryable, ``(request type, reply type on success)``. A failure answers
#: ``ok: false`` with ``error``, as the reply type or as a plain ``Reply``.
VERBS: dict[str, tuple[str, str]] = {
    "robot.state": ("Empty", "StateReply"),  # the latest published state
    "robot.mode": ("ModeRequest", "Reply"),
    "robot.gripper": ("GripperRequest", "Reply"),
    "robot.execute": ("ExecuteRequest", "ExecuteReply"),
    "robot.stop": ("StopRequest", "Reply"),
    "robot.estop": ("StopRequest", "Reply"),
    "robot.teach": ("TeachRequest", "Reply"),
    "robot.guide": ("GuideRequest", "GuideReply"),
    "robot.home": ("Empty", "ExecuteReply"),
    "robot.sim_scene": ("Empty", "SimSceneReply"),
    "robot.sim_layout": ("SimLayoutRequest", "SimSceneReply"),
    "perception.capture": ("CaptureRequest", "SceneReply"),
    "skills.list": ("Empty", "SkillListReply"),
    "skills.predict": ("PredictRequest", "PredictReply"),
    "skills.train": ("TrainRequest", "DataReply"),
    "skills.combine": ("CombineRequest", "DataReply"),
    "skills.check_compat": ("CompatRequest", "DataReply"),
    "skills.delete": ("NameRequest", "Reply"),
    "agent.say": ("SayRequest", "SayReply"),
    "recorder.episodes": ("Empty", "EpisodeListReply"),
    "recorder.read": ("ReadEpisodeRequest", "ReadEpisodeReply"),
    "*.health": ("Empty", "HealthReply"),
}


def timeout(verb: str) -> float:
    return TIMEOUTS.get(verb, TIMEOUTS["default"])
