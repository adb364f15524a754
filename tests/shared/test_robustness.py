"""One bad message never stops a receiver; oversized messages are refused; ErrorEvents are rate-limited.

All through real Zenoh sessions. The regression at the heart of it: a uint8 array sent as a *list*
holding -1 raised ``OverflowError`` inside ``codec.decode``; the subscriber caught only
``DecodeError``, so its worker thread died, and the recorder's ``sub:sw/<id>/**`` stopped
recording everything while it still reported healthy.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable

import msgpack
import numpy as np
import pytest

from shared import codec
from shared.bus import ERROR_EVENTS_PER_SECOND, Bus, BusTimeout, Received, RemoteError
from shared.messages import (
    AgentMessage,
    DataReply,
    Empty,
    ErrorEvent,
    Reply,
    RobotState,
    ServiceStatus,
)
from tests.shared.procs import spawn_cli, stop, wait_line


def state(i: int) -> RobotState:
    return RobotState(
        t_sim=float(i),
        q=np.zeros(7),
        dq=np.zeros(7),
        tau=np.zeros(7),
        ee_pose=np.array([0.5, 0, 0.4, 0, 0, 0, 1.0]),
        gripper=1.0,
        mode="idle",
    )


def uint8_list_holding_minus_one() -> bytes:
    """The message that stopped all recording: a CameraImage whose uint8 ``rgb`` is a list with -1."""
    env = {
        "type": "CameraImage",
        "version": 1,
        "id": "",
        "created": 0.0,
        "source": "",
        "payload": {
            "stamp": 0.0,
            "rgb": [[[-1, 0, 0]]],
            "intrinsics": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "camera_pose": [0, 0, 1, 1, 0, 0, 0],
        },
    }
    return msgpack.packb(env)


def wait_for(cond: Callable[[], bool], timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def test_the_overflow_message_is_a_decode_error() -> None:
    data = uint8_list_holding_minus_one()
    assert len(data) < 200  # as small as the one that was found
    with pytest.raises(codec.DecodeError, match="do not fit uint8") as info:
        codec.decode(data)
    assert info.value.kind == "validation"


def test_a_recording_subscriber_keeps_receiving_after_the_overflow_message(robot_id: str) -> None:
    """What the recorder does (``subscribe_received`` on ``sw/<id>/**``), through real sessions."""
    got: list[Received] = []
    errors: list[ErrorEvent] = []
    with Bus("recorder", robot_id) as rec, Bus("cli", robot_id, status_period=None) as sender:
        sub = rec.subscribe_received(rec.keys.all, got.append)
        sender.subscribe(sender.keys.event("ErrorEvent"), ErrorEvent, errors.append)
        assert sender.wait_matching(sender.keys.perception_image, timeout=10)
        time.sleep(0.2)
        sender.publish(sender.keys.robot_state, state(0))
        sender.publish_raw(sender.keys.perception_image, uint8_list_holding_minus_one())
        for i in range(1, 6):
            sender.publish(sender.keys.robot_state, state(i))
        assert wait_for(lambda: len([r for r in got if r.envelope.type == "RobotState"]) >= 6)
        states = [r.message.t_sim for r in got if isinstance(r.message, RobotState)]
        assert states == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]  # nothing after the bad one was lost
        assert sub.invalid == 1 and not sub.dead
        assert rec.dead_workers() == [] and rec.status().healthy
        assert wait_for(lambda: any(e.source == "recorder" for e in errors))
        bad = [e for e in errors if e.source == "recorder"]
        assert bad[0].kind == "validation" and "uint8" in bad[0].error
        assert bad[0].key == f"sw/{robot_id}/perception/image"


def test_a_callback_that_raises_anything_does_not_kill_the_subscriber(robot_id: str) -> None:
    seen: list[float] = []

    def callback(msg: RobotState) -> None:
        seen.append(msg.t_sim)
        if msg.t_sim == 1.0:
            raise SystemExit("a callback that exits")  # not an Exception: ended the thread before
        if msg.t_sim == 2.0:
            raise RecursionError("deep")

    with Bus("robot", robot_id) as bus:
        sub = bus.subscribe(bus.keys.robot_state, RobotState, callback)
        time.sleep(0.2)
        for i in range(5):
            bus.publish(bus.keys.robot_state, state(i))
        assert wait_for(lambda: len(seen) == 5), seen
        assert not sub.dead and bus.counters.handler_errors == 2
        assert bus.status().healthy


def test_a_dead_worker_makes_the_service_unhealthy(robot_id: str) -> None:
    """A worker that died anyway (simulated: its queue gets the stop sentinel without a close)."""
    statuses: list[ServiceStatus] = []
    with Bus("robot", robot_id, status_period=0.2) as bus, Bus("cli", robot_id, status_period=None) as cli:
        cli.subscribe(cli.keys.status("robot"), ServiceStatus, statuses.append)
        sub = bus.subscribe(bus.keys.robot_state, RobotState, lambda _m: None)
        loop = threading.Thread(target=lambda: None, name="control-loop")
        loop.start()
        bus.register_worker("control-loop", loop)
        loop.join()
        assert bus.dead_workers() == ["control-loop"]
        bus.unregister_worker("control-loop")
        assert bus.status().healthy
        sub._queue.put(None)  # the worker thread ends, nobody closed the subscription
        assert wait_for(lambda: sub.dead)
        assert bus.dead_workers() == [f"sub:sw/{robot_id}/robot/state"]
        assert wait_for(lambda: bool(statuses) and not statuses[-1].healthy)
        assert statuses[-1].dead_workers == [f"sub:sw/{robot_id}/robot/state"]


def test_error_events_are_rate_limited_and_every_invalid_message_is_counted(robot_id: str) -> None:
    n = 100
    errors: list[Received] = []
    statuses: list[ServiceStatus] = []
    with Bus("robot", robot_id, status_period=0.2) as robot, Bus("cli", robot_id, status_period=None) as cli:
        robot_sub = robot.subscribe(robot.keys.robot_state, RobotState, lambda _m: None)
        cli.subscribe_received(cli.keys.event("ErrorEvent"), errors.append)
        cli.subscribe(cli.keys.status("robot"), ServiceStatus, statuses.append)
        assert cli.wait_matching(cli.keys.robot_state, timeout=10)
        time.sleep(0.3)
        for i in range(n):
            cli.publish_raw(cli.keys.robot_state, b"\xc1 not msgpack %d" % i)
        cli.publish(cli.keys.robot_state, state(0))
        assert wait_for(lambda: robot_sub.received == n + 1)
        assert wait_for(lambda: bool(statuses) and statuses[-1].invalid == n)
        time.sleep(0.5)  # any late ErrorEvent arrives
    assert robot_sub.invalid == n and robot.counters.invalid == n
    mine = [r for r in errors if isinstance(r.message, ErrorEvent) and r.message.source == "robot"]
    created = sorted(r.envelope.created for r in mine)
    windows = int(created[-1] - created[0]) + 2  # 1 s windows the events can fall into
    assert ERROR_EVENTS_PER_SECOND <= len(mine) <= ERROR_EVENTS_PER_SECOND * windows < n, (len(mine), windows)
    assert all(isinstance(r.message, ErrorEvent) and r.message.kind == "decode" for r in mine)


def test_ten_10_mb_chat_messages_are_refused_not_delivered(robot_id: str) -> None:
    """AgentMessage.text once had no limit: 10 x 10 MB were all recorded."""
    with pytest.raises(ValueError, match="at most 16000 characters"):
        AgentMessage(role="user", text="x" * 10_000_000)
    huge = msgpack.packb(
        {
            "type": "AgentMessage",
            "version": 1,
            "id": "x",
            "created": 1.0,
            "source": "t",
            "payload": {"role": "user", "text": "x" * 10_000_000},
        }
    )
    with pytest.raises(codec.DecodeError, match="exceeds its limit of 65536 bytes") as info:
        codec.decode(huge)
    assert info.value.kind == "oversized"
    got: list[Received] = []
    with Bus("recorder", robot_id) as rec, Bus("cli", robot_id, status_period=None) as sender:
        sub = rec.subscribe_received(rec.keys.all, got.append)
        assert sender.wait_matching(sender.keys.agent_messages, timeout=10)
        time.sleep(0.2)
        for _ in range(10):
            sender.publish_raw(sender.keys.agent_messages, huge)
        sender.publish(sender.keys.agent_messages, AgentMessage(role="user", text="hello"))
        assert wait_for(lambda: sub.received >= 11, timeout=30)
        assert wait_for(lambda: any(isinstance(r.message, AgentMessage) for r in got))
    chat = [r for r in got if isinstance(r.message, AgentMessage)]
    assert [r.message.text for r in chat if isinstance(r.message, AgentMessage)] == ["hello"]
    assert sub.invalid == 10


def test_encode_refuses_a_message_over_its_size_limit() -> None:
    with pytest.raises(codec.MessageTooLarge, match="DataReply of .* exceeds its limit of 16777216"):
        codec.encode(DataReply(data={"blob": "y" * (17 * 1024 * 1024)}))


def test_a_handler_that_exits_or_answers_too_much_still_answers(robot_id: str) -> None:
    def exits(_req: Empty) -> Reply:
        raise SystemExit("handler exits")

    def too_big(_req: Empty) -> Reply:
        return DataReply(data={"blob": "y" * (17 * 1024 * 1024)})

    with Bus("skills", robot_id) as server, Bus("cli", robot_id, status_period=None) as cli:
        server.queryable(server.keys.skills_list, Empty, exits)
        server.queryable(server.keys.skills_check_compat, Empty, too_big)
        with pytest.raises(RemoteError, match="SystemExit: handler exits"):
            cli.get(cli.keys.skills_list, Empty(), Reply, timeout=5.0)
        with pytest.raises(RemoteError, match="could not be sent: MessageTooLarge") as info:
            cli.get(cli.keys.skills_check_compat, Empty(), DataReply, timeout=10.0)
        assert not isinstance(info.value, BusTimeout)
        # and it keeps serving
        with pytest.raises(RemoteError, match="SystemExit"):
            cli.get(cli.keys.skills_list, Empty(), Reply, timeout=5.0)
        assert server.counters.handler_errors == 3


def test_bus_echo_survives_bad_payloads(robot_id: str) -> None:
    echo = spawn_cli("--robot-id", robot_id, "bus", "echo", "**", "--count", "4", "--timeout", "60")
    try:
        wait_line(echo, "echo sw/", timeout=30)
        with Bus("cli", robot_id, status_period=None) as bus:
            assert bus.wait_matching(bus.keys.robot_state, timeout=20)
            time.sleep(0.3)
            bus.publish_raw(bus.keys.perception_image, uint8_list_holding_minus_one())
            bytes_inside = {
                "type": "DataReply",
                "version": 1,
                "id": "d",
                "created": 1.0,
                "source": "t",
                "payload": {"ok": True, "data": {"raw": b"\x00\x01"}},  # valid, but not JSON
            }
            bus.publish_raw(bus.keys.key("skills", "x"), msgpack.packb(bytes_inside, use_bin_type=True))
            nested = {**bytes_inside, "payload": {"data": {"k": "DEEP"}}}  # then 900 maps deep:
            deep = msgpack.packb(nested).replace(msgpack.packb("DEEP"), b"\x81\xa1k" * 900 + b"\xc0")
            bus.publish_raw(bus.keys.key("skills", "y"), deep)
            bus.publish(bus.keys.robot_state, state(7))
            assert echo.wait(timeout=30) == 0
    finally:
        stop(echo)
    out = wait_line(echo, "RobotState")
    lines = [ln for ln in echo._line_reader.text().splitlines() if ln.strip()]  # type: ignore[attr-defined]
    assert any(ln.startswith(f"INVALID sw/{robot_id}/perception/image (validation)") for ln in lines), lines
    assert any("DataReply" in ln and "raw" in ln for ln in lines), lines
    assert any(ln.startswith(f"INVALID sw/{robot_id}/skills/y (decode)") and "deeper" in ln for ln in lines)
    assert '"t_sim":7.0' in out
    assert not any("Traceback" in ln for ln in lines)
    json.dumps(lines)  # printable lines only
