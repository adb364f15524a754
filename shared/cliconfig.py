"""Flags and configs kept in step: each command's config class, the bridge from parsed flags to a
config, and the check that no flag drifts from its field.

Why: the commands' flags were the only description of a service's settings, written by hand in
each ``cli.py``; a renamed field or a changed default in one place silently disagreed with the
other. Now each command names its config (:data:`COMMAND_CONFIGS`, built from
:mod:`shared.config` and :mod:`shared.command_configs`); handlers turn the parsed
``argparse.Namespace`` into that config (:func:`config_from_args`) and domain code takes the
config, never the namespace; :func:`check_parser` lists every flag that is not a field of its
command's config or whose default differs (tests/shared/test_cliconfig.py runs it on every
command of ``skillweave``).

A flag whose parser default is ``None`` leaves the value to the config (its default, or its
variable); a flag given on the command line wins over both.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from shared import command_configs as cc
from shared import config as cfg

C = TypeVar("C", bound=cfg.Config)

#: The config of each command, by its words after ``skillweave``.
COMMAND_CONFIGS: dict[str, type[cfg.Config]] = {
    "demo": cfg.DemoConfig,
    "eval": cfg.EvalConfig,
    "retrain": cc.RebuildConfig,
    "router": cc.RouterConfig,
    "bus echo": cc.BusEchoConfig,
    "bus alive": cfg.BusConfig,
    "bus spec": cc.BusSpecConfig,
    "up": cfg.UpConfig,
    "robot": cfg.RobotConfig,
    "robot serve": cfg.RobotConfig,
    "robot teach": cc.TeachConfig,
    "teach": cc.TeachTaskConfig,
    "robot demo": cfg.BusConfig,
    "robot guide": cc.GuideConfig,
    "robot home": cfg.BusConfig,
    "robot mode": cfg.BusConfig,
    "robot gripper": cfg.BusConfig,
    "robot stop": cfg.BusConfig,
    "robot state": cfg.BusConfig,
    "robot execute": cc.ExecuteConfig,
    "estop": cc.EstopConfig,
    "perception": cfg.PerceptionConfig,
    "calibrate": cc.CalibrateConfig,
    "scene": cc.SceneConfig,
    "skills": cfg.BusConfig,  # prints its help
    "skills serve": cfg.SkillsConfig,
    "skills train": cc.TrainConfig,
    "skills predict": cc.PredictConfig,
    "skills list": cc.SkillsQueryConfig,
    "skills show": cc.SkillsQueryConfig,
    "skills delete": cc.SkillsQueryConfig,
    "skills combine": cc.CombineConfig,
    "skills check-compat": cc.CombineConfig,
    "skills synth": cc.SynthConfig,
    "skills rebuild": cc.RebuildConfig,
    "agent": cfg.AgentConfig,
    "say": cc.SayConfig,
    "chat": cc.SayConfig,
    "schema": cfg.BusConfig,  # prints its help
    "schema generate": cc.SchemaGenerateConfig,
    "recorder": cfg.RecorderConfig,
    "recordings list": cc.RecordingsConfig,
    "recordings show": cc.RecordingsConfig,
    "recordings repair": cc.RecordingsConfig,
    "replay": cc.ReplayConfig,
    "view": cfg.ViewerConfig,
    "web": cfg.WebConfig,
    "health": cc.HealthConfig,
}

#: Flags every command has that are no setting of a service (output and help).
NOT_SETTINGS = frozenset({"help", "version", "verbose", "quiet"})


def config_from_args(cls: type[C], args: argparse.Namespace, **overrides: Any) -> C:
    """The ``cls`` config of parsed flags: each field the namespace holds (not None) wins over
    the field's variable and default; ``overrides`` win over both. A bad value is a
    :class:`shared.cli.CommandError` naming the flag (no traceback for users)."""
    from shared.cli import CommandError

    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    given = {k: v for k, v in vars(args).items() if k in names and v is not None}
    given.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return cls.from_env(**given)
    except (cfg.ConfigError, TypeError, ValueError) as exc:
        raise CommandError(str(exc), code=2) from None


def bus_config(args: argparse.Namespace) -> cfg.BusConfig:
    """The global bus flags as a :class:`shared.config.BusConfig`."""
    return config_from_args(cfg.BusConfig, args)


class DeprecatedAlias(argparse.Action):
    """A flag's old name: hidden from ``--help``; it still works, and says once on stderr that it
    is deprecated and what replaces it."""

    def __init__(self, option_strings: Sequence[str], dest: str, new: str = "", **kw: Any) -> None:
        self.new = new
        kw.setdefault("help", argparse.SUPPRESS)
        super().__init__(option_strings, dest, **kw)

    def __call__(
        self, parser: argparse.ArgumentParser, ns: argparse.Namespace, values: Any, option: str | None = None
    ) -> None:
        print(f"warning: {option} is deprecated; use {self.new}", file=sys.stderr)
        setattr(ns, self.dest, values)


def add_deprecated_alias(parser: argparse.ArgumentParser, old: str, new: str, **kw: Any) -> None:
    """``old`` as a hidden, warning alias of the flag ``new`` (same destination)."""
    dest = next(a.dest for a in parser._actions if new in a.option_strings)
    parser.add_argument(old, dest=dest, action=DeprecatedAlias, new=new, default=argparse.SUPPRESS, **kw)


# -- the drift check -------------------------------------------------------------------------------


def iter_commands(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """``(words, parser)`` of every command below ``parser`` that has a handler (aliases once)."""
    if path and parser.get_default("func") is not None:
        yield " ".join(path), parser
    seen: set[int] = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                if id(sub) in seen:
                    continue
                seen.add(id(sub))
                yield from iter_commands(sub, (*path, name))


@contextmanager
def clean_environment() -> Iterator[None]:
    """Without any listed variable set (so defaults are compared with defaults)."""
    saved = {k: os.environ.pop(k) for k in list(os.environ) if k in cfg.VARIABLES}
    try:
        yield
    finally:
        os.environ.update(saved)


def check_parser(
    words: str, parser: argparse.ArgumentParser, configs: Mapping[str, type[cfg.Config]] = COMMAND_CONFIGS
) -> list[str]:
    """What is wrong between command ``words``'s flags and its config: a flag with no field, or a
    default (other than None) that is not the field's (both evaluated with no variable set)."""
    cls = configs.get(words)
    if cls is None:
        return [f"{words}: no config class in shared.cliconfig.COMMAND_CONFIGS"]
    with clean_environment():
        defaults = cls()
        types_ = cls.field_types()
    problems = []
    for action in parser._actions:
        if not action.option_strings or action.dest in NOT_SETTINGS:
            continue
        flag = max(action.option_strings, key=len)
        if isinstance(action, DeprecatedAlias):
            continue
        if action.dest not in types_:
            problems.append(f"{words} {flag}: no field {action.dest!r} in {cls.__name__}")
            continue
        if action.default is None or action.default is argparse.SUPPRESS:
            continue
        want = getattr(defaults, action.dest)
        try:
            got = cfg.convert(action.default, types_[action.dest], flag)
        except cfg.ConfigError as exc:
            problems.append(f"{words} {flag}: default {action.default!r}: {exc}")
            continue
        if got != want:
            problems.append(
                f"{words} {flag}: parser default {action.default!r}, {cls.__name__}.{action.dest} {want!r}"
            )
    return problems
