"""Configuration: every ``SKILLWEAVE_*`` environment variable, every default folder, one config
dataclass per service.

Why one module: the variables used to be read in fifteen files, the skill library's folder was
resolved in two of them (with the same rule written twice), and a command's flag defaults were
the only record of a service's settings. Here:

- :data:`VARIABLES` lists each variable the project reads, with its default and meaning; :func:`env`
  is the one reader (an unlisted ``SKILLWEAVE_*`` name is a programming error, not a silent None);
- :class:`Paths`-style resolvers (:func:`skills_dir`, :func:`recordings_dir`, :func:`data_dir`,
  :func:`calibration_file`, :func:`service_calibration_file`, :func:`tasks_dir`) say where things
  are: the explicit value, else the variable, else the default;
- a config per service (:class:`RobotConfig`, :class:`PerceptionConfig`, :class:`SkillsConfig`,
  :class:`AgentConfig`, :class:`RecorderConfig`, :class:`ViewerConfig`, :class:`WebConfig`, :class:`UpConfig`,
  :class:`DemoConfig`, :class:`EvalConfig`) whose defaults work as they are; ``from_env()`` fills the
  fields that have a variable. :mod:`shared.cliconfig` builds them from parsed flags, and its test
  checks that every flag of every command is a field of that command's config with the same default.

Importing this module is cheap (standard library only): the command line imports it for ``--help``.
"""

from __future__ import annotations

import dataclasses
import os
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, TypeVar, Union

#: The repository's root (``tasks/`` lives there unless ``$SKILLWEAVE_TASKS`` says otherwise).
REPO_ROOT = Path(__file__).resolve().parents[1]
#: the repository's task folder (the default of :func:`tasks_dir`)
REPO_TASKS = REPO_ROOT / "tasks"


class ConfigError(ValueError):
    """A setting has a value that cannot be used (says which variable or field, and why)."""


@dataclass(frozen=True)
class Variable:
    """One environment variable the project reads."""

    name: str
    default: str | None
    meaning: str


_VARS = (
    Variable("SKILLWEAVE_ROBOT_ID", "arm0", "robot id in every key expression sw/<robot_id>/..."),
    Variable("SKILLWEAVE_BUS_PORT", "7447", "the well-known Zenoh port of the default peer config"),
    Variable("ZENOH_CONFIG", None, "a Zenoh JSON5 config file instead of the loopback peer default"),
    Variable("SKILLWEAVE_SKILLS", "skills", "the skill library folder"),
    Variable("SKILLWEAVE_RECORDINGS", "recordings", "the folder of MCAP recordings"),
    Variable("SKILLWEAVE_DATA", None, "the user's data folder (default $XDG_DATA_HOME/skillweave)"),
    Variable("SKILLWEAVE_CALIBRATION", None, "the camera calibration file"),
    Variable("SKILLWEAVE_TASKS", None, "the task registry folder (default tasks/ of the repository)"),
    Variable("SKILLWEAVE_BLAS_THREADS", "1", "BLAS threads of the skill engine (0: the library's default)"),
    Variable("SKILLWEAVE_EMBED_THREADS", "1", "torch threads of the agent's sentence embedder"),
    Variable("SKILLWEAVE_LLM_BASE_URL", None, "chat-completions base URL of an OpenAI-compatible server"),
    Variable("SKILLWEAVE_LLM_MODEL", None, "model name on that server"),
    Variable("SKILLWEAVE_LLM_API_KEY", None, "its API key (the default --api-key-env)"),
    Variable("OPENAI_API_KEY", None, "the API key when SKILLWEAVE_LLM_API_KEY is not set"),
    Variable("SKILLWEAVE_WEB_PORT", "9090", "the web viewer's HTTP port"),
    Variable("SKILLWEAVE_GRPC_PORT", "9876", "the viewer's rerun gRPC port"),
    Variable("SKILLWEAVE_PUBLIC_HOST", "127.0.0.1", "the host name the viewer's links use"),
    Variable("SKILLWEAVE_WEB_TOKEN", None, "the token `skillweave web` requires on every request"),
    Variable("SKILLWEAVE_WEB_HOST", "127.0.0.1", "the address `skillweave web` binds (not loopback: token)"),
    Variable("SKILLWEAVE_WEB_HTTP_PORT", "8080", "the HTTP port of `skillweave web` (the page)"),
    Variable("XDG_DATA_HOME", None, "the base of the default data folder"),
)

#: Every variable the project reads, by name.
VARIABLES: dict[str, Variable] = {v.name: v for v in _VARS}

ENV_ROBOT_ID = "SKILLWEAVE_ROBOT_ID"
ENV_BUS_PORT = "SKILLWEAVE_BUS_PORT"
ENV_ZENOH_CONFIG = "ZENOH_CONFIG"
ENV_SKILLS = "SKILLWEAVE_SKILLS"
ENV_RECORDINGS = "SKILLWEAVE_RECORDINGS"
ENV_DATA = "SKILLWEAVE_DATA"
ENV_CALIBRATION = "SKILLWEAVE_CALIBRATION"
ENV_TASKS = "SKILLWEAVE_TASKS"
ENV_LLM_API_KEY = "SKILLWEAVE_LLM_API_KEY"

#: The perception service's calibration file when nothing else is said: relative to the folder it
#: runs in (compose mounts one there); commands run from anywhere use :func:`calibration_file`.
SERVICE_CALIBRATION = Path("calibration") / "scene_camera.yaml"


def env(name: str, environ: Mapping[str, str] | None = None) -> str | None:
    """The value of variable ``name`` (None when unset or empty); the one place they are read.

    ``name`` must be in :data:`VARIABLES`: a typo would otherwise read as "not set" forever."""
    if name not in VARIABLES:
        raise KeyError(f"{name} is not a known variable (add it to shared.config.VARIABLES)")
    value = (os.environ if environ is None else environ).get(name)
    return value if value else None


def env_int(name: str, environ: Mapping[str, str] | None = None) -> int:
    """Variable ``name`` as an integer (its listed default when unset)."""
    raw = env(name, environ)
    default = VARIABLES[name].default
    text = raw if raw is not None else default
    if text is None:
        raise KeyError(f"{name} has no default; use env()")
    try:
        return int(text)
    except ValueError:
        raise ConfigError(f"${name}={raw!r} is not an integer") from None


def env_str(name: str, environ: Mapping[str, str] | None = None) -> str | None:
    """Variable ``name``, else its listed default (None when it has none)."""
    return env(name, environ) or VARIABLES[name].default


# -- folders and files ---------------------------------------------------------------------------


def _explicit_or(name: str, explicit: str | os.PathLike[str] | None) -> Path | None:
    if explicit:
        return Path(explicit).expanduser()
    value = env(name)
    return Path(value).expanduser() if value else None


def skills_dir(explicit: str | os.PathLike[str] | None = None) -> Path:
    """The skill library folder: ``explicit``, else ``$SKILLWEAVE_SKILLS``, else ``./skills``."""
    return _explicit_or(ENV_SKILLS, explicit) or Path("skills")


def recordings_dir(explicit: str | os.PathLike[str] | None = None) -> Path:
    """The recordings folder: ``explicit``, else ``$SKILLWEAVE_RECORDINGS``, else ``./recordings``."""
    return _explicit_or(ENV_RECORDINGS, explicit) or Path("recordings")


def data_dir() -> Path:
    """The user's skillweave data folder: ``$SKILLWEAVE_DATA``, else
    ``$XDG_DATA_HOME/skillweave``, else ``~/.local/share/skillweave`` (not created here)."""
    explicit = env(ENV_DATA)
    if explicit:
        return Path(explicit).expanduser()
    base = env("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return Path(base) / "skillweave"


def calibration_file(explicit: str | os.PathLike[str] | None = None) -> Path:
    """The camera calibration a command that runs perception in-process reads, and makes on
    first use: ``explicit``, else ``$SKILLWEAVE_CALIBRATION``, else
    ``<data_dir()>/calibration/scene_camera.yaml`` — never a ``calibration/`` folder of the
    current directory the user did not ask for. It depends on the simulated camera only, so one
    file serves every run (the first one calibrates, ~30 s)."""
    return _explicit_or(ENV_CALIBRATION, explicit) or data_dir() / "calibration" / "scene_camera.yaml"


def service_calibration_file(explicit: str | os.PathLike[str] | None = None) -> Path:
    """The perception *service*'s calibration: ``explicit``, else ``$SKILLWEAVE_CALIBRATION``,
    else :data:`SERVICE_CALIBRATION` in the folder it runs in (a deployment's mounted file;
    ``skillweave up`` and the demo pass the variable)."""
    return _explicit_or(ENV_CALIBRATION, explicit) or SERVICE_CALIBRATION


def tasks_dir(explicit: str | os.PathLike[str] | None = None) -> Path:
    """The task registry: ``explicit``, else ``$SKILLWEAVE_TASKS``, else ``tasks/`` of the repository."""
    return _explicit_or(ENV_TASKS, explicit) or REPO_TASKS


# -- configs -------------------------------------------------------------------------------------

C = TypeVar("C", bound="Config")


def setting(default: Any = None, *, env: str | None = None, factory: Any = None, help: str = "") -> Any:
    """A config field: ``default`` (or ``factory()``, evaluated when the config is made), filled
    from variable ``env`` by :meth:`Config.from_env`; ``help`` is the flag's text."""
    if env is not None and env not in VARIABLES:
        raise KeyError(f"{env} is not a known variable")
    meta = {"env": env, "help": help}
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


def _base_type(hint: Any) -> tuple[Any, bool]:
    """(the type, whether None is allowed) of an annotation like ``int | None``."""
    origin = typing.get_origin(hint)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return (args[0] if len(args) == 1 else str), True
    return hint, False


def convert(value: Any, hint: Any, what: str) -> Any:
    """``value`` (a flag's or a variable's) as the field's type; :class:`ConfigError` if it is not."""
    base, optional = _base_type(hint)
    if value is None:
        if optional:
            return None
        raise ConfigError(f"{what} must be given")
    origin = typing.get_origin(base)
    try:
        if base is bool:
            if isinstance(value, str):
                low = value.strip().lower()
                if low not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
                    raise ValueError(value)
                return low in ("1", "true", "yes", "on")
            return bool(value)
        if base is Path:
            return Path(value).expanduser()
        if origin in (tuple, list):
            (item,) = typing.get_args(base)[:1] or (str,)
            seq = value.split(",") if isinstance(value, str) else list(value)
            out = [convert(v, item, what) for v in seq]
            return tuple(out) if origin is tuple else out
        if base in (int, float, str):
            return base(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{what}={value!r} is not a valid {getattr(base, '__name__', base)}") from None
    return value


class Config:
    """What every service config can do (a mixin of the dataclasses below)."""

    #: The service name of the config (for messages).
    service: ClassVar[str] = ""

    @classmethod
    def field_types(cls) -> dict[str, Any]:
        hints = typing.get_type_hints(cls)
        return {f.name: hints[f.name] for f in dataclasses.fields(cls)}  # type: ignore[arg-type]

    @classmethod
    def from_env(cls: type[C], environ: Mapping[str, str] | None = None, **overrides: Any) -> C:
        """The defaults, with each field that names a variable filled from it when set, then
        ``overrides`` (None: keep)."""
        types_ = cls.field_types()
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            name = f.metadata.get("env")
            raw = env(name, environ) if name else None
            if raw is not None:
                values[f.name] = convert(raw, types_[f.name], f"${name}")
        for key, value in overrides.items():
            if key not in types_:
                raise ConfigError(f"{cls.__name__} has no field {key!r}")
            if value is not None:
                values[key] = convert(value, types_[key], key)
        return cls(**values)

    def replace(self: C, **changes: Any) -> C:
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload, no-any-return]


@dataclass(frozen=True)
class BusConfig(Config):
    """Where a process finds the bus (the global flags ``--robot-id`` and ``--zenoh-config``)."""

    robot_id: str = setting(
        "arm0", env=ENV_ROBOT_ID, help="robot id in every key expression sw/<robot_id>/..."
    )
    zenoh_config: str | None = setting(None, env=ENV_ZENOH_CONFIG, help="Zenoh JSON5 config file")


@dataclass(frozen=True)
class RobotConfig(BusConfig):
    """``skillweave robot serve``."""

    service: ClassVar[str] = "robot"
    speed: float = setting(1.0, help="execution speed factor (0: as fast as the physics allows)")
    timestep: float = setting(0.002, help="physics timestep (s)")
    scene_seed: int = setting(0, help="seed of the simulated scene")
    #: what drives the arm: a backend name (``sim``: services.sim.robot_backend) or module:function
    driver: str = setting("sim")
    #: no effect: the robot never asks perception (teaching clients hand it the scene); accepted
    #: so old command lines still run
    no_perception: bool = setting(
        False, help="accepted for old command lines; the robot never asks perception"
    )


@dataclass(frozen=True)
class PerceptionConfig(BusConfig):
    """``skillweave perception``."""

    service: ClassVar[str] = "perception"
    calibration: Path = setting(factory=service_calibration_file, env=ENV_CALIBRATION)
    no_auto_calibrate: bool = setting(False)
    declared: str | None = setting(None)
    #: the camera backend: ``sim`` (the simulated camera) or a module path
    camera: str = setting("sim")
    period: float = setting(1.0)
    width: int = setting(640)
    height: int = setting(480)
    depth_noise: bool = setting(False)


@dataclass(frozen=True)
class SkillsConfig(BusConfig):
    """``skillweave skills serve`` (and every ``skills`` command: the library and recordings)."""

    service: ClassVar[str] = "skills"
    library: Path = setting(factory=skills_dir, env=ENV_SKILLS, help="skill library folder")
    recordings: Path = setting(factory=recordings_dir, env=ENV_RECORDINGS, help="recordings folder")
    blas_threads: int = setting(1, env="SKILLWEAVE_BLAS_THREADS")


@dataclass(frozen=True)
class LLMConfig(Config):
    """The model behind the agent and the schema generator."""

    backend: str = setting("offline")
    base_url: str | None = setting(None, env="SKILLWEAVE_LLM_BASE_URL")
    model: str | None = setting(None, env="SKILLWEAVE_LLM_MODEL")
    api_key_env: str = setting(ENV_LLM_API_KEY)
    timeout: float = setting(60.0)

    def api_key(self) -> str | None:
        """The key from the variable ``api_key_env`` names (keys are never flags), else
        ``$OPENAI_API_KEY`` (as :class:`services.agent.openai_client.ClientConfig` falls back)."""
        value = os.environ.get(self.api_key_env) or None
        return value or (env("OPENAI_API_KEY") if self.api_key_env == ENV_LLM_API_KEY else None)


@dataclass(frozen=True)
class AgentConfig(BusConfig, LLMConfig):
    """``skillweave agent`` (and ``say``/``chat``, which build the same agent)."""

    service: ClassVar[str] = "agent"
    library: Path = setting(factory=skills_dir, env=ENV_SKILLS, help="skill library folder")
    motion_margin: float = setting(30.0)
    embed_threads: int = setting(1, env="SKILLWEAVE_EMBED_THREADS")


@dataclass(frozen=True)
class RecorderConfig(BusConfig):
    """``skillweave recorder``."""

    service: ClassVar[str] = "recorder"
    dir: Path = setting(factory=recordings_dir, env=ENV_RECORDINGS)
    no_foxglove: bool = setting(False)


@dataclass(frozen=True)
class ViewerConfig(BusConfig):
    """``skillweave view``."""

    service: ClassVar[str] = "viewer"
    recording: str | None = setting(None)
    serve: bool = setting(False)
    spawn: bool = setting(False)
    save: str | None = setting(None)
    summary: str | None = setting(None)
    web_port: int = setting(9090, env="SKILLWEAVE_WEB_PORT")
    grpc_port: int = setting(9876, env="SKILLWEAVE_GRPC_PORT")
    public_host: str = setting("127.0.0.1", env="SKILLWEAVE_PUBLIC_HOST")
    duration: float | None = setting(None)
    sigma: float = setting(2.0)
    max_ellipsoids: int = setting(30)
    no_depth: bool = setting(False)


@dataclass(frozen=True)
class WebConfig(BusConfig):
    """``skillweave web``: the browser frontend (services/web). Bound to loopback by default;
    bound elsewhere every request must carry the token (``$SKILLWEAVE_WEB_TOKEN``, else one made
    and printed at start). The token is never a flag: a flag shows in every process listing."""

    service: ClassVar[str] = "web"
    host: str = setting(
        "127.0.0.1",
        env="SKILLWEAVE_WEB_HOST",
        help="address to listen on (not loopback: a token is required)",
    )
    #: the page's port; $SKILLWEAVE_WEB_PORT is the rerun viewer's (older name, kept)
    port: int = setting(8080, env="SKILLWEAVE_WEB_HTTP_PORT", help="HTTP port")
    token: str | None = setting(None, env="SKILLWEAVE_WEB_TOKEN")


#: Values of ``up --restart`` (compose's names).
RESTART_MODES = ("no", "on-failure", "unless-stopped")


@dataclass(frozen=True)
class UpConfig(BusConfig):
    """``skillweave up``: which services, and the restart policy (see services/stack/supervisor.py)."""

    service: ClassVar[str] = "up"
    services: str | None = setting(None)
    router: bool = setting(False)
    dry_run: bool = setting(False)
    restart: str = setting("unless-stopped")
    max_restarts: int | None = setting(None)
    backoff: float = setting(0.5)
    backoff_max: float = setting(30.0)
    reset_after: float = setting(30.0)

    def service_names(self) -> list[str] | None:
        """``--services`` as a list (None: all)."""
        return [n.strip() for n in self.services.split(",")] if self.services else None


@dataclass(frozen=True)
class DemoConfig(Config):
    """``skillweave demo``."""

    service: ClassVar[str] = "demo"
    quick: bool = setting(False)
    seed: int = setting(0)
    workdir: Path = setting(Path("demo-run"))
    json: bool = setting(False)
    calibration: Path = setting(factory=calibration_file, env=ENV_CALIBRATION)
    #: the task folder (None: $SKILLWEAVE_TASKS, else tasks/ of the repository)
    tasks: Path | None = setting(None)


@dataclass(frozen=True)
class EvalConfig(Config):
    """``skillweave eval``."""

    service: ClassVar[str] = "eval"
    skill: str = setting("grasp_and_place")
    episodes: int = setting(20)
    seed: int = setting(0)
    demos: int | None = setting(None)
    no_perception: bool = setting(False)
    library: Path | None = setting(None)
    calibration: Path = setting(factory=calibration_file, env=ENV_CALIBRATION)
    json: bool = setting(False)
    #: the task folder (None: $SKILLWEAVE_TASKS, else tasks/ of the repository)
    tasks: Path | None = setting(None)
