"""Each service starts from its config, built in code: the parsed flags stop at the command line.

Why: ``run_service(args)`` took the ``argparse.Namespace`` and read it with ``getattr``, so a
service could only be started the way the command line starts it, and a renamed flag broke the
service silently. Now every entry point is typed with its :mod:`shared.config` dataclass, the
command's handler builds that config from the flags (:func:`shared.cliconfig.config_from_args`)
and the bus is opened from it (:meth:`shared.bus.Bus.from_config`).
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import logging
import os
import signal
import subprocess
import sys
import time
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from shared import config as cfg
from shared.bus import Bus, free_port
from shared.eventlog import summarize
from shared.messages import Empty, HealthReply
from tests.shared.procs import REPO, LineReader, spawn_cli, stop, wait_line

#: (module, entry function, the config it takes)
ENTRIES = [
    ("services.agent.service", "run_service", cfg.AgentConfig),
    ("services.perception.service", "run_service", cfg.PerceptionConfig),
    ("services.robot.serve", "run_service", cfg.RobotConfig),
    ("services.recorder.service", "run_service", cfg.RecorderConfig),
    ("services.skills.service", "main", cfg.SkillsConfig),
    ("services.viewer.cli", "view", cfg.ViewerConfig),
    ("services.stack.up", "run_up", cfg.UpConfig),
    ("services.demo.main_job", "run_demo", cfg.DemoConfig),
]


@pytest.mark.parametrize(("module", "name", "config"), ENTRIES, ids=[e[0].split(".")[1] for e in ENTRIES])
def test_each_service_entry_takes_its_config_not_the_parsed_flags(
    module: str, name: str, config: type[cfg.Config]
) -> None:
    entry = getattr(importlib.import_module(module), name)
    # the configs' names resolve also where a module imports them only for type checking
    hints = typing.get_type_hints(entry, localns={**vars(cfg), "argparse": argparse})
    first = next(iter(inspect.signature(entry).parameters))
    assert hints[first] is config, (module, hints)
    assert argparse.Namespace not in hints.values()
    built = config(robot_id="x1") if issubclass(config, cfg.BusConfig) else config()  # in code, no argparse
    assert isinstance(built, config)


@pytest.fixture
def clean_env(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """No variable of shared.config set (the expected configs are their plain defaults); the
    logging that ``main()`` sets up is put back afterwards."""
    for name in cfg.VARIABLES:
        monkeypatch.delenv(name, raising=False)
    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    yield
    root.setLevel(level)
    root.handlers[:] = handlers


#: the commands below, by the id of their test case
CASES = ("recorder", "robot-serve", "robot", "perception", "agent", "skills", "view", "up")


def _flags_cases(tmp: Path) -> dict[str, tuple[list[str], str, str, cfg.Config]]:
    """``(argv, module, entry, the config the entry must get)`` of each case."""
    lib = tmp / "lib"
    lib.mkdir(exist_ok=True)
    cases = [
        (
            ["--robot-id", "r1", "recorder", "--dir", str(tmp / "rec"), "--no-foxglove"],
            "services.recorder.service",
            "run_service",
            cfg.RecorderConfig(robot_id="r1", dir=tmp / "rec", no_foxglove=True),
        ),
        (
            [
                "--robot-id",
                "r2",
                "robot",
                "serve",
                "--speed",
                "2",
                "--driver",
                "elsewhere",
                "--no-perception",
            ],
            "services.robot.serve",
            "run_service",
            cfg.RobotConfig(robot_id="r2", speed=2.0, driver="elsewhere", no_perception=True),
        ),
        (
            ["robot", "--scene-seed", "5", "--timestep", "0.001"],
            "services.robot.serve",
            "run_service",
            cfg.RobotConfig(scene_seed=5, timestep=0.001),
        ),
        (
            ["perception", "--period", "0", "--width", "320", "--calibration", str(tmp / "c.yaml")],
            "services.perception.service",
            "run_service",
            cfg.PerceptionConfig(period=0.0, width=320, calibration=tmp / "c.yaml"),
        ),
        (
            ["agent", "--motion-margin", "12", "--library", str(lib), "--timeout", "5"],
            "services.agent.service",
            "run_service",
            cfg.AgentConfig(motion_margin=12.0, library=lib, timeout=5.0),
        ),
        (
            ["--robot-id", "r3", "skills", "serve", "--library", str(lib)],
            "services.skills.service",
            "main",
            cfg.SkillsConfig(robot_id="r3", library=lib),
        ),
        (
            ["view", "--summary", "x.rrd", "--sigma", "3", "--web-port", "9999"],
            "services.viewer.cli",
            "view",
            cfg.ViewerConfig(summary="x.rrd", sigma=3.0, web_port=9999),
        ),
        (
            ["up", "--services", "recorder", "--backoff", "1", "--restart", "no"],
            "services.stack.up",
            "run_up",
            cfg.UpConfig(services="recorder", backoff=1.0, restart="no"),
        ),
    ]
    return dict(zip(CASES, cases, strict=True))


@pytest.mark.parametrize("case", CASES)
def test_the_command_line_builds_the_config_and_hands_it_over(
    case: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, clean_env: None
) -> None:
    from shared.cli import main

    argv, module, name, want = _flags_cases(tmp_path)[case]
    got: list[Any] = []

    def entry(conf: Any, *_: Any, **__: Any) -> int:
        got.append(conf)
        return 7

    monkeypatch.setattr(importlib.import_module(module), name, entry)
    assert main(argv) == 7
    assert got == [want]


def test_the_recorder_started_from_a_config_in_code_answers_health_through_a_router(
    tmp_path: Path, robot_id: str
) -> None:
    """No flags at all: the child builds a RecorderConfig in code whose only way to the bus is its
    ``zenoh_config`` (client mode, the router's port), and records into its ``dir``."""
    port = free_port()
    client = tmp_path / "client.json5"
    client.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:' + str(port) + '"] },'
        " scouting: { multicast: { enabled: false } } }"
    )
    out_dir = tmp_path / "episodes"
    code = (
        "import sys\n"
        "from services.recorder.service import run_service\n"
        "from shared.config import RecorderConfig\n"
        f"conf = RecorderConfig(robot_id={robot_id!r}, zenoh_config={str(client)!r}, dir={str(out_dir)!r})\n"
        "sys.exit(run_service(conf))\n"
    )
    router = spawn_cli("router", "--listen", f"tcp/127.0.0.1:{port}")
    child = None
    try:
        wait_line(router, "router", timeout=30)
        child = subprocess.Popen(
            [sys.executable, "-c", code],
            cwd=REPO,
            env={**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"},
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        lines = LineReader(child)
        lines.wait_for(f"recorder: recording sw/{robot_id}/** into {out_dir}/", timeout=60)
        with Bus("cli", robot_id, config_file=str(client), status_period=None, liveliness=False) as bus:
            assert bus.session.info.routers_zid(), "not connected to the router"
            reply = bus.get(bus.keys.health("recorder"), Empty(), HealthReply, timeout=10.0)
        assert reply.status is not None and reply.status.service == "recorder"
        assert reply.status.ready and reply.status.healthy
        deadline = time.monotonic() + 20  # it records its own 1 Hz status, in the configured folder
        while not list(out_dir.glob("*_session.mcap")) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert stop(child, signal.SIGTERM, timeout=20) == 0, lines.text()
        files = list(out_dir.glob("*_session.mcap"))
        assert len(files) == 1 and summarize(files[0])["complete"], (files, lines.text())
    finally:
        if child is not None:
            stop(child, signal.SIGTERM)
        stop(router)
