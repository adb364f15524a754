"""The options of the commands that are not a service's settings (``skills train``'s
hyper-parameters, ``robot teach``'s count...), as configs like those of :mod:`shared.config`.

Why here and not beside each handler: :func:`shared.cliconfig.check_parser` walks every command
and compares its flags with its config; keeping the configs in ``shared`` (standard library only)
lets it do that without importing any service. Each class extends the config of the service the
command talks to, so a command sees the same library, recordings and bus settings as the service.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from shared.config import (
    AgentConfig,
    BusConfig,
    Config,
    LLMConfig,
    SkillsConfig,
    calibration_file,
    recordings_dir,
    setting,
    skills_dir,
)


@dataclass(frozen=True)
class RouterConfig(BusConfig):
    """``skillweave router``."""

    listen: list[str] | None = setting(None)


@dataclass(frozen=True)
class BusEchoConfig(BusConfig):
    """``skillweave bus echo``."""

    json: bool = setting(False)
    full: bool = setting(False)
    count: int = setting(0)
    timeout: float = setting(0.0)


@dataclass(frozen=True)
class BusSpecConfig(Config):
    """``skillweave bus spec``."""

    out: Path | None = setting(None)
    check: bool = setting(False)


@dataclass(frozen=True)
class TeachConfig(BusConfig):
    """``skillweave robot teach``."""

    demos: int = setting(3)
    seed: int = setting(0)
    dir: Path = setting(Path("recordings"))
    speed: float = setting(0.0)
    timeout: float = setting(600.0)
    #: the task folder (None: $SKILLWEAVE_TASKS, else tasks/ of the repository)
    tasks: Path | None = setting(None)


@dataclass(frozen=True)
class TeachTaskConfig(BusConfig):
    """``skillweave teach NAME --describe "..."``: a new task without code (services/demo/teach.py)."""

    #: the new task's name (lower case and _), the file name in the task folder
    name: str = setting("")
    #: what the task is, as a person says it; the schema is made from it
    describe: str | None = setting(None)
    #: comma-separated catalogue objects that are the frames (None: every object detected)
    objects: str | None = setting(None)
    #: how many demonstrations
    demos: int = setting(5)
    #: the task folder it is written to (None: $SKILLWEAVE_TASKS, else tasks/ of the repository)
    tasks: Path | None = setting(None)
    #: a scripted path (the task files' waypoint format) followed through robot/guide, not the keyboard
    path: Path | None = setting(None)
    #: drag the arm with the mouse in MuJoCo's viewer instead of the keyboard (needs a display)
    viewer: bool = setting(False)
    #: seed of the scripted path's human-like variation and of --scatter's layouts
    seed: int = setting(0)
    #: the scene from the simulator's ground truth, not perception
    no_perception: bool = setting(False)
    #: simulation: comma-separated objects laid out anew before each demonstration
    scatter: str | None = setting(None)
    #: how success is judged (inside | on): the task file's success predicates; None: none
    judge: str | None = setting(None)
    #: replace a task of that name in the folder
    overwrite: bool = setting(False)
    #: guide messages per second
    rate: float = setting(50.0)
    #: keyboard: the starting fraction of a person's top speeds
    speed_scale: float = setting(0.25)
    #: s to wait for the training
    timeout: float = setting(300.0)


@dataclass(frozen=True)
class GuideConfig(BusConfig):
    """``skillweave robot guide``: the keyboard, the viewer's mouse (``--viewer``), or a scripted
    path (``--path``)."""

    #: the demonstration's task (a --path task file names its own)
    task: str | None = setting(None)
    #: a path file in the task files' format (path: waypoints: ...) instead of the keyboard
    path: Path | None = setting(None)
    #: drag the arm with the mouse in MuJoCo's viewer instead of the keyboard (needs a display)
    viewer: bool = setting(False)
    #: seed of the path's human-like variation
    seed: int = setting(0)
    #: keyboard: the starting fraction of a person's top speeds (0.4 m/s, 1.2 rad/s)
    speed_scale: float = setting(0.25)
    #: --path: plan from the simulator's ground truth instead of perception's scene
    no_perception: bool = setting(False)
    #: guide messages per second (the robot lets go 0.1 s after the last)
    rate: float = setting(50.0)


@dataclass(frozen=True)
class ExecuteConfig(BusConfig):
    """``skillweave robot execute``."""

    wait: bool = setting(False)
    retime: bool = setting(False)


@dataclass(frozen=True)
class EstopConfig(BusConfig):
    """``skillweave estop``."""

    reason: str = setting("")


@dataclass(frozen=True)
class CalibrateConfig(Config):
    """``skillweave calibrate``."""

    views: int = setting(15)
    out: Path | None = setting(None)
    seed: int = setting(0)
    pixel_noise: float = setting(0.0)
    method: str = setting("park")
    camera: str = setting("sim")
    fit_distortion: bool = setting(False)
    json: bool = setting(False)


@dataclass(frozen=True)
class SceneConfig(BusConfig):
    """``skillweave scene``."""

    json: bool = setting(False)
    offline: bool = setting(False)
    camera: str = setting("sim")
    sim_seed: int | None = setting(None)
    objects: int | None = setting(None)
    calibration: Path = setting(factory=calibration_file)
    save_image: Path | None = setting(None)
    timeout: float | None = setting(None)


@dataclass(frozen=True)
class TrainConfig(SkillsConfig):
    """``skillweave skills train``: what to learn from and the TP-KMP hyper-parameters."""

    demos: Path | None = setting(None)
    #: here: the MCAP files to learn from (``--recordings``), not the folder of the service
    recordings: list[Path] | None = setting(None)  # type: ignore[assignment]
    task: str | None = setting(None)
    name: str | None = setting(None)
    schema: Path | None = setting(None)
    components: int = setting(26)
    lam: float = setting(0.1)
    lam_c: float | None = setting(None)
    length_scale: float = setting(0.1)
    kernel: str = setting("matern52")
    points: int = setting(150)
    shrinkage: float = setting(0.5)
    seed: int = setting(0)
    overwrite: bool = setting(False)
    json: bool = setting(False)


@dataclass(frozen=True)
class PredictConfig(SkillsConfig):
    """``skillweave skills predict``."""

    frames: str | None = setting(None)
    points: int | None = setting(None)
    duration: float | None = setting(None)
    json: bool = setting(False)
    no_cov: bool = setting(False)


@dataclass(frozen=True)
class SkillsQueryConfig(SkillsConfig):
    """``skillweave skills list | show | delete``."""

    json: bool = setting(False)


@dataclass(frozen=True)
class CombineConfig(SkillsConfig):
    """``skillweave skills combine | check-compat``."""

    sources: list[str] | None = setting(None)
    name: str | None = setting(None)
    manipulate: str = setting("auto")
    schema: Path | None = setting(None)
    rho_max: float = setting(30.0)
    no_gripper_arbitration: bool = setting(False)
    overwrite: bool = setting(False)
    json: bool = setting(False)


@dataclass(frozen=True)
class SynthConfig(Config):
    """``skillweave skills synth``."""

    demos: int = setting(4)
    seed: int = setting(0)
    out: Path = setting(Path("demos.json"))
    frames_out: Path | None = setting(None)


@dataclass(frozen=True)
class RebuildConfig(SkillsConfig):
    """``skillweave retrain`` / ``skills rebuild``: the library from recordings alone."""

    #: the recordings folder(s) or files to rebuild from (``--recordings``)
    recordings: list[Path] | None = setting(None)  # type: ignore[assignment]

    overwrite: bool = setting(False)
    json: bool = setting(False)


@dataclass(frozen=True)
class SayConfig(AgentConfig):
    """``skillweave say | chat``."""

    json: bool = setting(False)
    scene: Path | None = setting(None)
    dry_run: bool = setting(False)
    confirm: bool = setting(False)
    #: the agent service's conversation (None: "default" for say, a new one per chat)
    session: str | None = setting(None)


@dataclass(frozen=True)
class SchemaGenerateConfig(LLMConfig):
    """``skillweave schema generate``."""

    library: Path = setting(factory=skills_dir)
    name: str | None = setting(None)
    description: str | None = setting(None)
    field: list[str] = setting(factory=list)
    images: list[str] | None = setting(None)
    combine: list[str] | None = setting(None)
    out: Path | None = setting(None)


@dataclass(frozen=True)
class RecordingsConfig(Config):
    """``skillweave recordings list | show | repair``."""

    dir: Path = setting(factory=recordings_dir)
    json: bool = setting(False)
    output: Path | None = setting(None)
    force: bool = setting(False)


@dataclass(frozen=True)
class ReplayConfig(BusConfig):
    """``skillweave replay``."""

    speed: float = setting(1.0)
    keep_robot_id: bool = setting(False)
    wait: float = setting(1.0)


@dataclass(frozen=True)
class HealthConfig(BusConfig):
    """``skillweave health``."""

    timeout: float = setting(3.0)
