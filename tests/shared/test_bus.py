"""The bus between real processes: verbs, errors, timeouts, malformed input, liveliness."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Iterator

import msgpack
import numpy as np
import pytest

from shared import codec
from shared.bus import Bus, BusTimeout, NoResponder, RemoteError
from shared.messages import DataReply, Empty, ErrorEvent, ModeRequest, Reply, RobotState, Scene, ServiceStatus
from tests.shared.procs import spawn_peer as spawn
from tests.shared.procs import wait_line


@pytest.fixture
def server(robot_id: str) -> Iterator[subprocess.Popen[str]]:
    proc = spawn("server", robot_id)
    wait_line(proc, "ready")
    yield proc
    if proc.poll() is None:
        proc.stdin.close()  # type: ignore[union-attr]
        proc.wait(timeout=10)


def test_get_reply_error_reply_and_timeouts(server: subprocess.Popen[str], robot_id: str) -> None:
    with Bus("cli", robot_id) as bus:
        assert bus.wait_alive("robot", timeout=10.0)
        reply = bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"), Reply, timeout=5.0)
        assert reply.ok and reply.error is None

        # the handler raises: the caller gets an error reply, the server keeps serving
        with pytest.raises(RemoteError, match="ValueError: idle is refused") as info:
            bus.get(bus.keys.robot_mode, ModeRequest(mode="idle"), Reply, timeout=5.0)
        assert info.value.reply is not None and info.value.reply.ok is False
        assert bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"), Reply, timeout=5.0).ok

        # invalid request (wrong type for the verb) -> error reply, not a hang
        with pytest.raises(RemoteError, match="invalid request"):
            bus.get(bus.keys.robot_mode, Empty(), Reply, timeout=5.0)

        # handler takes 3 s, the caller waits 0.5 s: BusTimeout after ~0.5 s
        t0 = time.monotonic()
        with pytest.raises(BusTimeout) as timeout_info:
            bus.get(bus.keys.robot_mode, ModeRequest(mode="zero_gravity"), Reply, timeout=0.5)
        elapsed = time.monotonic() - t0
        assert not isinstance(timeout_info.value, NoResponder)
        assert 0.45 <= elapsed < 2.5, elapsed  # upper bound loose: the machine is shared

        # nobody serves this key: returns at once, far below its 5 s timeout
        t0 = time.monotonic()
        with pytest.raises(NoResponder):
            bus.get(bus.keys.skills_list, Empty(), Reply, timeout=5.0)
        assert time.monotonic() - t0 < 1.0  # vs its 5 s timeout


def _envelope(type_name: str, payload: dict, version: int = 1) -> bytes:
    env = {"type": type_name, "version": version, "id": "x", "created": time.time(), "source": "test",
           "payload": payload}
    return msgpack.packb(env, default=codec._default, use_bin_type=True)


def _state_payload() -> dict:
    s = RobotState(t_sim=1.0, q=np.zeros(7), dq=np.zeros(7), tau=np.zeros(7),
                   ee_pose=np.array([0.5, 0, 0.4, 0, 0, 0, 1.0]), gripper=1.0, mode="idle")
    return s.model_dump(mode="python")


def malformed_payloads() -> dict[str, bytes]:
    wrong_types = {**_state_payload(), "q": "seven joints", "gripper": "open"}
    nan = {**_state_payload(), "q": np.array([0, 0, np.nan, 0, 0, 0, 0.0])}
    huge = {**_state_payload(), "q": np.zeros(8_000_001, dtype=np.uint8)}
    lying_header = msgpack.packb(
        {"type": "RobotState", "version": 1, "id": "x", "created": 0.0, "source": "t",
         "payload": {**_state_payload(), "q": msgpack.ExtType(1, msgpack.packb(["float64", [10**9]]))}},
        default=codec._default, use_bin_type=True)
    return {
        "garbage": b"\x00\xff\x13 this is not msgpack \xc1\xc1",
        "not_a_map": msgpack.packb([1, 2, 3]),
        "wrong_types": _envelope("RobotState", wrong_types),
        "nan": _envelope("RobotState", nan),
        "huge_array": _envelope("RobotState", huge),
        "huge_array_header": lying_header,
        "future_version": _envelope("RobotState", _state_payload(), version=99),
        "unknown_type": _envelope("Bogus", {}),
        "wrong_message_for_key": codec.encode(Scene(stamp=0.0)),
    }


def test_malformed_payloads_are_rejected_counted_and_reported(server: subprocess.Popen[str],
                                                              robot_id: str) -> None:
    bad = malformed_payloads()
    errors: list[ErrorEvent] = []
    statuses: list[ServiceStatus] = []
    with Bus("cli", robot_id) as bus:
        bus.subscribe(bus.keys.event("ErrorEvent"), ErrorEvent, errors.append)
        bus.subscribe(bus.keys.status("robot"), ServiceStatus, statuses.append)
        assert bus.wait_matching(bus.keys.robot_state, timeout=10.0)
        time.sleep(0.3)
        for data in bad.values():
            bus.publish_raw(bus.keys.robot_state, data)
            time.sleep(0.05)
        bus.publish_raw(bus.keys.robot_state, codec.encode(RobotState.model_validate(_state_payload())))
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and (len(errors) < len(bad) or not statuses
                                               or statuses[-1].invalid < len(bad)):
            time.sleep(0.1)
        counts = bus.get(bus.keys.robot_home, Empty(), DataReply, timeout=5.0).data
    assert server.poll() is None, "the receiving process died"
    assert counts["valid"] == 1 and counts["last"] == 1.0
    assert counts["invalid"] == len(bad)
    assert counts["received"] == len(bad) + 1
    robot_errors = [e for e in errors if e.source == "robot"]
    assert len(robot_errors) == len(bad)
    kinds = {e.kind for e in robot_errors}
    assert {"decode", "validation", "version", "type", "oversized"} <= kinds
    assert all(e.key == f"sw/{robot_id}/robot/state" for e in robot_errors)
    assert any("NaN" in e.error for e in robot_errors)
    assert statuses and statuses[-1].invalid == len(bad) and statuses[-1].received >= len(bad) + 1


def test_liveliness_reports_a_killed_process(robot_id: str) -> None:
    events: list[tuple[str, bool]] = []
    with Bus("cli", robot_id) as bus:
        bus.watch_alive("robot", lambda s, alive: events.append((s, alive)))
        proc = spawn("server", robot_id)
        wait_line(proc, "ready")
        deadline = time.monotonic() + 10
        while ("robot", True) not in events and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ("robot", True) in events
        assert "robot" in bus.alive_services()
        proc.kill()
        proc.wait()
        t0 = time.monotonic()
        while ("robot", False) not in events and time.monotonic() - t0 < 15:
            time.sleep(0.05)
        assert ("robot", False) in events
        assert time.monotonic() - t0 < 5.0, "token loss took longer than 5 s"


def test_publish_subscribe_between_processes_loses_nothing(robot_id: str) -> None:
    n = 2000
    sub = spawn("subscriber", robot_id, str(n))
    wait_line(sub, "ready")
    pub = spawn("publisher", robot_id, str(n), "1000")
    assert wait_line(pub, f"sent {n} in", timeout=60)
    assert wait_line(sub, "got", timeout=60) == f"got {n} True"
    for p in (sub, pub):
        p.wait(timeout=20)


def test_in_process_subscriber_callback_errors_are_reported(robot_id: str) -> None:
    errors: list[ErrorEvent] = []
    with Bus("robot", robot_id) as bus:
        bus.subscribe(bus.keys.event("ErrorEvent"), ErrorEvent, errors.append)

        def bad_callback(_msg: RobotState) -> None:
            raise RuntimeError("callback bug")

        sub = bus.subscribe(bus.keys.robot_state, RobotState, bad_callback)
        time.sleep(0.2)
        msg = RobotState.model_validate(_state_payload())
        bus.publish(bus.keys.robot_state, msg)
        bus.publish(bus.keys.robot_state, msg)
        deadline = time.monotonic() + 5
        while len(errors) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert sub.received == 2 and sub.invalid == 0
        assert [e.kind for e in errors] == ["handler", "handler"]
        assert "callback bug" in errors[0].error
        assert bus.counters.handler_errors == 2


def test_a_fresh_session_reaches_a_peer_that_does_not_hold_the_well_known_port(robot_id: str) -> None:
    """What a one-shot command does: open, ask at once. The server is reachable only via gossip."""
    holder = spawn("subscriber", robot_id, "1")  # first process: takes the well-known port
    wait_line(holder, "ready")
    server = spawn("server", robot_id)
    wait_line(server, "ready")
    time.sleep(0.5)
    try:
        for _ in range(3):
            with Bus("cli", robot_id, status_period=None) as bus:
                t0 = time.monotonic()
                assert bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"), Reply, timeout=5.0).ok
                assert time.monotonic() - t0 < 2.0
                assert {"robot", "agent"} <= bus.alive_services()
    finally:
        for p in (holder, server):
            p.kill()
            p.wait()


def test_bad_configuration_and_names_are_clear_errors(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from shared.bus import BusError

    broken = tmp_path / "broken.json5"
    broken.write_text("{ mode: 'peer', listen: { endpoints: [")
    with pytest.raises(BusError, match="cannot open a Zenoh session .*broken.json5"):
        Bus("cli", "arm0", config_file=str(broken))
    with pytest.raises(BusError, match="cannot open a Zenoh session"):
        Bus("cli", "arm0", config_file=str(tmp_path / "missing.json5"))
    with pytest.raises(ValueError, match="robot id 'arm/0' is not usable"):
        Bus("cli", "arm/0")
    with pytest.raises(ValueError, match="service 'a b' is not usable"):
        Bus("a b", "arm0")
