"""The shipped router config enforces the access control it claims, on real Zenoh sessions.

A Zenoh session in router mode loaded from config/zenoh/router.json5 (listen endpoint and the
credentials path moved to this test's port and checkout), and one real :class:`shared.bus.Bus`
per process, each from its own config/zenoh/clients/<service>.json5.
"""

from __future__ import annotations

import json
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from shared.bus import Bus, BusError, NoResponder, free_port
from shared.cli import main
from shared.keys import Keys
from shared.messages import Empty, ErrorEvent, Reply

ZENOH_DIR = Path(__file__).resolve().parents[2] / "config" / "zenoh"
USERS = [line.split(":", 1)[0] for line in (ZENOH_DIR / "users.txt").read_text().split()]
COMMANDERS = {"agent", "cli"}


def motion_keys(keys: Keys) -> list[str]:
    return [keys.robot_execute, keys.robot_mode, keys.robot_gripper, keys.robot_teach, keys.robot_home]


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[int, Path]]:
    """The router on a free port, and the client configs rewritten to reach it."""
    port = free_port()
    conf = zenoh.Config.from_file(str(ZENOH_DIR / "router.json5"))
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(ZENOH_DIR / "users.txt")))
    router = zenoh.open(conf)
    folder = tmp_path_factory.mktemp("zenoh-clients")
    for src in [*(ZENOH_DIR / "clients").glob("*.json5"), ZENOH_DIR / "client.json5"]:
        text = src.read_text().replace(
            '["tcp/router:7447", "tcp/127.0.0.1:7447"]', f'["tcp/127.0.0.1:{port}"]'
        )
        text = text.replace('"tcp/127.0.0.1:7447"', f'"tcp/127.0.0.1:{port}"').replace("30000", "3000")
        (folder / src.name).write_text(text)
    try:
        yield port, folder
    finally:
        router.close()


def bus(service: str, robot_id: str, folder: Path, **kw: object) -> Bus:
    return Bus(service, robot_id, config_file=str(folder / f"{service}.json5"), **kw)  # type: ignore[arg-type]


def ok(_request: Empty) -> Reply:
    return Reply()


def answered(b: Bus, key: str) -> bool:
    try:
        b.get(key, None, Reply, timeout=2.0)
        return True
    except NoResponder:
        return False


def test_only_agent_and_cli_command_motion_everyone_may_stop(stack: tuple[int, Path]) -> None:
    _port, folder = stack
    rid = "acl" + uuid.uuid4().hex[:6]
    with bus("robot", rid, folder) as robot, bus("agent", rid, folder) as agent:
        keys = robot.keys
        for key in [*motion_keys(keys), keys.robot_stop, keys.robot_estop]:
            robot.queryable(key, None, ok)
        agent.queryable(keys.agent_say, None, ok)
        time.sleep(0.3)
        results: dict[str, dict[str, bool]] = {}
        for user in USERS:
            b = agent if user == "agent" else bus(user, rid, folder)
            try:
                results[user] = {
                    key.rsplit("/", 1)[1]: answered(b, key)
                    for key in [*motion_keys(keys), keys.agent_say, keys.robot_stop, keys.robot_estop]
                }
            finally:
                if b is not agent:
                    b.close()
    for user, row in results.items():
        allowed = user in COMMANDERS
        assert {k: row[k] for k in ("execute", "mode", "gripper", "teach", "home", "say")} == dict.fromkeys(
            ("execute", "mode", "gripper", "teach", "home", "say"), allowed
        ), (user, row)
        assert row["stop"] and row["estop"], (user, row)
    assert set(results) == set(USERS) and len(USERS) == 7


def test_wildcards_puts_impersonation_and_fake_tokens_are_refused(stack: tuple[int, Path]) -> None:
    _port, folder = stack
    rid = "acl" + uuid.uuid4().hex[:6]
    with (
        bus("robot", rid, folder) as robot,
        bus("cli", rid, folder) as cli,
        bus("perception", rid, folder) as perception,
        bus("skills", rid, folder) as skills,
    ):
        keys = robot.keys
        robot.queryable(keys.robot_execute, None, ok)
        puts: list[str] = []
        robot.session.declare_subscriber(keys.robot_execute, lambda s: puts.append(bytes(s.payload).decode()))
        # an impersonated verb: skills serving the robot's home
        fake = skills.session.declare_queryable(keys.robot_home, lambda q: q.reply(keys.robot_home, b"fake"))
        # a fake liveliness token: perception pretending to be the agent the robot watches
        fake_token = perception.session.liveliness().declare_token(keys.alive("agent"))
        time.sleep(0.3)
        wildcard = [
            str(r.ok.key_expr)
            for r in perception.session.get(f"sw/{rid}/robot/*", timeout=1.0)
            if r.ok is not None
        ]
        assert wildcard == [], f"a wildcard query reached {wildcard}"
        everything = [
            str(r.ok.key_expr)
            for r in perception.session.get(f"sw/{rid}/**", timeout=1.0)
            if r.ok is not None
        ]
        assert keys.robot_execute not in everything
        assert answered(cli, keys.robot_execute), "the commander's query must get through"
        perception.session.put(keys.robot_execute, b"from perception")
        cli.session.put(keys.robot_execute, b"from cli")
        with pytest.raises(NoResponder):
            cli.get(keys.robot_home, None, Reply, timeout=1.0)
        alive = cli.alive_services(timeout=1.0)
        time.sleep(0.3)
        fake.undeclare()
        fake_token.undeclare()
    assert puts == ["from cli"]
    assert "agent" not in alive and {"robot", "cli", "perception"} <= alive, alive


def test_events_flow_from_everyone_and_health_works_through_the_router(
    stack: tuple[int, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    _port, folder = stack
    rid = "acl" + uuid.uuid4().hex[:6]
    got: list[str] = []
    with bus("recorder", rid, folder) as recorder, bus("skills", rid, folder) as skills:
        recorder.subscribe(recorder.keys.event("ErrorEvent"), ErrorEvent, lambda e: got.append(e.source))
        assert skills.wait_matching(skills.keys.event("ErrorEvent"), timeout=5.0)
        skills.emit(ErrorEvent(source="skills", kind="handler", error="test"))
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            time.sleep(0.05)
        assert got == ["skills"]
        cfg = str(folder / "viewer.json5")
        assert main(["--robot-id", rid, "--zenoh-config", cfg, "health", "skills", "--timeout", "5"]) == 0
        assert main(["--robot-id", rid, "--zenoh-config", cfg, "health", "robot", "--timeout", "1"]) == 1
    assert "skills: alive" in capsys.readouterr().out


def test_connections_without_valid_credentials_are_refused(stack: tuple[int, Path], tmp_path: Path) -> None:
    _port, folder = stack
    with pytest.raises((zenoh.ZError, BusError, RuntimeError)):
        Bus("intruder", "x", config_file=str(folder / "client.json5"))  # no credentials at all
    wrong = tmp_path / "wrong.json5"
    wrong.write_text((folder / "agent.json5").read_text().replace("agent-dev-", "guess-"))
    with pytest.raises((zenoh.ZError, BusError, RuntimeError)):
        Bus("agent", "x", config_file=str(wrong))


def test_replay_from_the_command_line_reaches_the_viewer(stack: tuple[int, Path]) -> None:
    """`skillweave replay` runs as the cli user under the name `replay` and republishes recorded keys."""
    _port, folder = stack
    rid = "acl" + uuid.uuid4().hex[:6]
    got: list[str] = []
    with (
        bus("viewer", rid, folder) as viewer,
        Bus("replay", rid, config_file=str(folder / "cli.json5")) as replay,
    ):
        for key in (viewer.keys.robot_state, viewer.keys.perception_scene, viewer.keys.event("PlanComputed")):
            viewer.session.declare_subscriber(key, lambda s: got.append(str(s.key_expr)))
        time.sleep(0.3)
        for key in (replay.keys.robot_state, replay.keys.perception_scene, replay.keys.event("PlanComputed")):
            replay.session.put(key, b"recorded")
        deadline = time.monotonic() + 3
        while len(got) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "replay" in viewer.alive_services(timeout=1.0)
    assert sorted(got) == sorted(
        [f"sw/{rid}/robot/state", f"sw/{rid}/perception/scene", f"sw/{rid}/events/PlanComputed"]
    )
