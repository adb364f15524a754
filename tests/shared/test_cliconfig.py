"""Flags and configs cannot drift: every flag of every ``skillweave`` command is a field of that
command's config (shared.cliconfig.COMMAND_CONFIGS) with the same default; the variables are read
in shared.config alone; ``--skills`` still works as a deprecated alias of ``--library``."""

from __future__ import annotations

import argparse
import re
import subprocess
from pathlib import Path

import pytest

from shared import config as cfg
from shared.cli import build_parser
from shared.cliconfig import COMMAND_CONFIGS, check_parser, config_from_args, iter_commands

ROOT = Path(__file__).resolve().parents[2]


def test_every_flag_of_every_command_is_a_field_of_its_config_with_the_same_default() -> None:
    parser = build_parser()
    commands = dict(iter_commands(parser))
    assert len(commands) >= 40  # every verb, at every depth
    problems = check_parser("", parser, {"": cfg.BusConfig})  # --robot-id, --zenoh-config
    flags = 0
    for words, sub in commands.items():
        problems += check_parser(words, sub)
        flags += sum(1 for a in sub._actions if a.option_strings)
    assert problems == []
    assert flags > 150
    # and no config is registered for a command that does not exist
    assert set(COMMAND_CONFIGS) <= set(commands) | {"skills", "schema"}


def test_the_check_finds_a_flag_without_field_and_a_default_that_drifted() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=21)
    p.add_argument("--no-such-setting", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    problems = check_parser("eval", p)
    assert len(problems) == 2
    assert "parser default 21, EvalConfig.episodes 20" in problems[0]
    assert "no field 'no_such_setting'" in problems[1]


def test_config_from_args_flag_wins_over_variable_wins_over_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(cfg.ENV_SKILLS, raising=False)
    ns = argparse.Namespace(library=None, motion_margin=12.5, robot_id="arm0")
    assert config_from_args(cfg.AgentConfig, ns).library == Path("skills")
    monkeypatch.setenv(cfg.ENV_SKILLS, "/from/env")
    c = config_from_args(cfg.AgentConfig, ns)
    assert c.library == Path("/from/env") and c.motion_margin == 12.5
    assert config_from_args(cfg.AgentConfig, argparse.Namespace(library="given")).library == Path("given")
    monkeypatch.setenv("SKILLWEAVE_WEB_PORT", "9191")
    assert cfg.ViewerConfig.from_env().web_port == 9191
    monkeypatch.setenv("SKILLWEAVE_WEB_PORT", "ninety")
    with pytest.raises(cfg.ConfigError, match=r"\$SKILLWEAVE_WEB_PORT='ninety' is not a valid int"):
        cfg.ViewerConfig.from_env()


def test_paths_resolve_in_one_place(monkeypatch: pytest.MonkeyPatch) -> None:
    for var in (cfg.ENV_SKILLS, cfg.ENV_RECORDINGS, cfg.ENV_TASKS, cfg.ENV_CALIBRATION):
        monkeypatch.delenv(var, raising=False)
    assert cfg.skills_dir() == Path("skills") and cfg.recordings_dir() == Path("recordings")
    assert cfg.tasks_dir() == ROOT / "tasks"
    assert cfg.service_calibration_file() == Path("calibration/scene_camera.yaml")
    monkeypatch.setenv(cfg.ENV_TASKS, "/t")
    monkeypatch.setenv(cfg.ENV_RECORDINGS, "/r")
    monkeypatch.setenv(cfg.ENV_CALIBRATION, "/c.yaml")
    assert cfg.tasks_dir() == Path("/t") and cfg.recordings_dir() == Path("/r")
    assert cfg.service_calibration_file() == Path("/c.yaml") == cfg.calibration_file()
    assert cfg.skills_dir("mine") == Path("mine")
    with pytest.raises(KeyError, match="SKILLWEAVE_TYPO is not a known variable"):
        cfg.env("SKILLWEAVE_TYPO")


def test_skillweave_variables_are_read_in_shared_config_alone() -> None:
    """No ``os.environ[...]``/``.get("SKILLWEAVE_...")`` outside shared/config.py."""
    read = re.compile(r"""(environ(\.get)?\(|environ\[|getenv\()\s*["'](SKILLWEAVE_|ZENOH_CONFIG)""")
    offenders = []
    for path in [*ROOT.glob("services/**/*.py"), *ROOT.glob("shared/*.py")]:
        if path.name == "config.py" and path.parent.name == "shared":
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if read.search(line) and not re.search(r"environ\[[^]]+\]\s*=[^=]", line):  # reads
                offenders.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert offenders == []


def test_skills_is_a_deprecated_alias_of_library(tmp_path: Path) -> None:
    parser = build_parser()
    ns = parser.parse_args(["agent", "--library", str(tmp_path)])
    assert config_from_args(cfg.AgentConfig, ns).library == tmp_path
    help_text = parser._subparsers._group_actions[0].choices["say"].format_help()  # type: ignore[union-attr]
    assert "--library" in help_text and "--skills" not in help_text
    r = subprocess.run(
        [
            str(ROOT / ".venv/bin/python"),
            "-m",
            "shared.cli",
            "schema",
            "generate",
            "--skills",
            str(tmp_path),
            "--name",
            "SkillPush",
            "--description",
            "Push an object.",
            "--field",
            "object_to_push:the object",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert "warning: --skills is deprecated; use --library" in r.stderr
    assert "action_name: SkillPush" in r.stdout
