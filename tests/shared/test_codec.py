"""msgpack codec: round trips keep values, dtypes and shapes; every kind of bad input is a DecodeError."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from shared import codec
from shared.messages import (
    CameraImage,
    CombineRequest,
    DemonstrationRecorded,
    NamedFrame,
    PredictReply,
    Reply,
    RobotState,
    Scene,
    SceneObject,
    SkillInfo,
    SkillListReply,
    ToolCall,
    ToolCallMade,
    Trajectory,
)


def robot_state() -> RobotState:
    rng = np.random.default_rng(0)
    return RobotState(
        t_sim=1.25,
        q=rng.normal(size=7),
        dq=rng.normal(size=7),
        tau=rng.normal(size=7),
        ee_pose=np.array([0.5, 0.1, 0.4, 0, 0, 0, 1.0]),
        gripper=0.3,
        mode="execute",
        execution_id="x1",
    )


def samples() -> list:  # type: ignore[type-arg]
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.5, 2.0, size=(48, 64)).astype(np.float32)
    depth[0, 0] = np.nan  # no return: allowed in depth
    n = 30
    traj = Trajectory(
        t=np.linspace(0, 3, n),
        pose=np.tile([0.4, 0, 0.2, 0, 0, 0, 1.0], (n, 1)),
        gripper=np.ones(n),
        position_cov=np.tile(np.eye(3) * 1e-4, (n, 1, 1)),
    )
    obj = SceneObject(
        name="mug",
        object_class="mug",
        pose=np.array([0.6, 0, 0, 0, 0, 0, 1.0]),
        size=np.array([0.1, 0.1, 0.1]),
        confidence=0.8,
        symmetry="none",
        yaw_known=False,
    )
    return [
        robot_state(),
        CameraImage(
            stamp=2.0,
            rgb=rng.integers(0, 255, size=(48, 64, 3), dtype=np.uint8),
            depth=depth,
            intrinsics=np.eye(3),
            camera_pose=np.array([0, 0, 1, 1, 0, 0, 0.0]),
        ),
        Scene(stamp=3.0, objects=[obj], image_id="i"),
        PredictReply(trajectory=traj, mean=rng.normal(size=(n, 9)), cov=np.tile(np.eye(9), (n, 1, 1))),
        DemonstrationRecorded(
            episode_id="e",
            task="pour",
            t=traj.t,
            pose=traj.pose,
            gripper=traj.gripper,
            q=rng.normal(size=(n, 7)),
            frames=[NamedFrame(name="mug", pose=obj.pose)],
        ),
        SkillListReply(skills=[SkillInfo(name="Pour", schema={"action_name": "Pour"}, n_frames=2)]),
        CombineRequest(sources=[("GraspAndPlace", "self.object"), ("Pour", "self.target")]),
        ToolCallMade(
            call=ToolCall(name="Pour", arguments={"object": "mug"}), attempt=2, valid=False, error="x"
        ),
        Reply(ok=False, error="boom"),
    ]


def assert_equal_models(a, b) -> None:  # type: ignore[no-untyped-def]
    da, db = a.model_dump(mode="python"), b.model_dump(mode="python")
    _eq(da, db)


def _eq(x, y) -> None:  # type: ignore[no-untyped-def]
    if isinstance(x, np.ndarray):
        assert isinstance(y, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)
    elif isinstance(x, dict):
        assert x.keys() == y.keys()
        for k in x:
            _eq(x[k], y[k])
    elif isinstance(x, (list, tuple)):
        assert len(x) == len(y)
        for u, v in zip(x, y, strict=True):
            _eq(u, v)
    else:
        assert x == y


@pytest.mark.parametrize("message", samples(), ids=lambda m: m.TYPE)
def test_round_trip_keeps_values_dtypes_and_shapes(message) -> None:  # type: ignore[no-untyped-def]
    data = codec.encode(message, source="tester", envelope_id="abc")
    back = codec.decode(data, type(message))
    assert type(back) is type(message)
    assert_equal_models(message, back)
    env = codec.decode_envelope(data)
    assert env.type == message.TYPE and env.version == message.VERSION
    assert env.id == "abc" and env.source == "tester" and env.created > 1.6e9


def test_arrays_travel_as_raw_bytes_not_lists() -> None:
    data = codec.encode(robot_state())
    raw = msgpack.unpackb(data, raw=False)  # no ext hook: arrays stay extension objects
    assert isinstance(raw["payload"]["q"], msgpack.ExtType) and raw["payload"]["q"].code == 1
    assert len(data) < 700  # 4 x 7 float64 + pose = 280 bytes of numbers, plus field names
    image = samples()[1]
    assert len(codec.encode(image)) < image.rgb.nbytes + image.depth.nbytes + 1000


def _raw(payload: dict, **env) -> bytes:  # type: ignore[no-untyped-def, type-arg]
    envelope = {
        "type": "RobotState",
        "version": 1,
        "id": "x",
        "created": 1.0,
        "source": "",
        "payload": payload,
        **env,
    }
    return msgpack.packb(envelope, default=codec._default, use_bin_type=True)


def good_payload() -> dict:  # type: ignore[type-arg]
    return robot_state().model_dump(mode="python")


@pytest.mark.parametrize(
    ("data", "kind", "text"),
    [
        (b"\xc1\xc1\xc1", "decode", "not a msgpack message"),
        (msgpack.packb("a string"), "decode", "must be a map"),
        (_raw(good_payload(), type="NoSuchType"), "type", "unknown message type"),
        (_raw(good_payload(), version=7), "version", "version 7 is not supported"),
        (_raw({**good_payload(), "q": np.zeros(6)}), "validation", "shape"),
        (_raw({**good_payload(), "q": "abc"}), "validation", "q"),
        (_raw({**good_payload(), "gripper": float("nan")}), "validation", "gripper"),
        (_raw({**good_payload(), "tau": np.array([np.inf] * 7)}), "validation", "NaN or infinite"),
        (
            _raw({**good_payload(), "q": np.zeros(7, dtype=np.float64), "extra_field": 1}),
            "validation",
            "extra",
        ),
        (_raw({**good_payload(), "mode": "dance"}), "validation", "mode"),
        (_raw({**good_payload(), "q": msgpack.ExtType(9, b"")}), "decode", "unknown msgpack extension"),
        (
            _raw(
                {**good_payload(), "q": msgpack.ExtType(1, msgpack.packb(["complex128", [7]]) + bytes(112))}
            ),
            "decode",
            "not allowed",
        ),
        (
            _raw({**good_payload(), "q": msgpack.ExtType(1, msgpack.packb(["float64", [7]]) + bytes(10))}),
            "decode",
            "body is",
        ),
        (
            _raw({**good_payload(), "q": msgpack.ExtType(1, msgpack.packb(["float64", [3000, 3000]]))}),
            "oversized",
            "exceeds the limit",
        ),
        (msgpack.packb({"type": "RobotState", "version": 1, "payload": None}), "validation", "payload"),
    ],
)
def test_bad_input_is_a_clear_decode_error(data: bytes, kind: str, text: str) -> None:
    with pytest.raises(codec.DecodeError, match=text) as info:
        codec.decode(data)
    assert info.value.kind == kind


def test_wrong_type_for_the_expected_model() -> None:
    with pytest.raises(codec.DecodeError, match="expected RobotState, got Scene") as info:
        codec.decode(codec.encode(Scene(stamp=0.0)), RobotState)
    assert info.value.kind == "type"
    # a subclass is accepted where its base is expected (error replies of any verb are Replies)
    assert isinstance(codec.decode(codec.encode(SkillListReply()), Reply), SkillListReply)


def test_oversized_message_is_rejected_before_parsing() -> None:
    with pytest.raises(codec.DecodeError, match="exceeds the limit") as info:
        codec.decode(b"\x00" * (codec.MAX_MESSAGE_BYTES + 1))
    assert info.value.kind == "oversized"


def test_encoding_refuses_what_cannot_travel() -> None:
    from shared.messages import Message

    class Untyped(Message):
        x: int = 1

    with pytest.raises(TypeError, match="no TYPE"):
        codec.encode(Untyped())


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("version", "1"),  # was accepted as version 1
        ("version", True),
        ("version", 1.0),
        ("version", -1),
        ("type", 5),
        ("type", b"RobotState"),
        ("id", 5),
        ("created", "now"),
        ("source", ["robot"]),
        ("payload", [1, 2]),
    ],
)
def test_envelope_fields_are_strict(field: str, value: object) -> None:
    env = {
        "type": "RobotState",
        "version": 1,
        "id": "x",
        "created": 1.0,
        "source": "",
        "payload": good_payload(),
    }
    data = msgpack.packb({**env, field: value}, default=codec._default, use_bin_type=True)
    with pytest.raises(codec.DecodeError, match=f"malformed envelope: {field}") as info:
        codec.decode(data)
    assert info.value.kind == "validation"
    assert isinstance(codec.decode(_raw(good_payload(), created=5)), RobotState)  # an int time is a time


@pytest.mark.parametrize(
    ("change", "text"),
    [
        ({"q": [0, 0, 0, 0, 0, 0, 2**70]}, "not a msgpack message"),  # msgpack cannot carry it
        ({"q": [0, 0, 0, 0, 0, 0, "a"]}, "elements must be numbers"),
        ({"q": [[0] * 7, [0]]}, "q"),  # ragged
        ({"q": [None] * 7}, "elements must be numbers"),
    ],
)
def test_arrays_sent_as_lists_are_validated(change: dict, text: str) -> None:  # type: ignore[type-arg]
    try:
        data = _raw({**good_payload(), **change})
    except (OverflowError, TypeError):
        return  # the sender's msgpack refused it already
    with pytest.raises(codec.DecodeError, match=text):
        codec.decode(data)


def test_integer_arrays_refuse_what_would_change_their_values() -> None:
    from shared.messages import CameraImage

    img = CameraImage(
        stamp=0.0,
        rgb=np.zeros((2, 2, 3), np.uint8),
        intrinsics=np.eye(3),
        camera_pose=np.array([0, 0, 1, 1, 0, 0, 0.0]),
    )
    payload = img.model_dump(mode="python")
    for rgb, text in [
        ([[[-1, 0, 0]]], "-1..0 do not fit uint8"),
        ([[[256, 0, 0]]], "0..256 do not fit uint8"),
        ([[[1.5, 0, 0]]], "dtype float64 where uint8"),
        (np.full((1, 1, 3), -1, np.int64), "do not fit uint8"),  # an ndarray used to wrap to 255
    ]:
        env = {
            "type": "CameraImage",
            "version": 1,
            "id": "x",
            "created": 1.0,
            "source": "",
            "payload": {**payload, "rgb": rgb},
        }
        with pytest.raises(codec.DecodeError, match=text):
            codec.decode(msgpack.packb(env, default=codec._default, use_bin_type=True))
    ok = {**payload, "rgb": [[[0, 128, 255]]]}
    env = {"type": "CameraImage", "version": 1, "id": "x", "created": 1.0, "source": "", "payload": ok}
    back = codec.decode(msgpack.packb(env, default=codec._default, use_bin_type=True), CameraImage)
    assert back.rgb.dtype == np.uint8 and back.rgb.tolist() == [[[0, 128, 255]]]


def test_deep_nesting_is_refused_before_any_model_sees_it() -> None:
    for depth in (40, 900, 5000):
        inner = b"\x91" * depth + b"\xc0"
        data = msgpack.packb({"type": "DataReply", "version": 1, "payload": {"data": {"k": "MARK"}}})
        data = data.replace(msgpack.packb("MARK"), inner)
        with pytest.raises(codec.DecodeError, match="nested deeper|not a msgpack message"):
            codec.decode(data)


def test_field_limits_give_clear_errors() -> None:
    from pydantic import ValidationError

    from shared.messages import ExecuteReply, NamedFrame, PredictRequest, RoleObject

    with pytest.raises(ValidationError, match="at most 256 items"):
        ExecuteReply(reasons=["r"] * 257)
    with pytest.raises(ValidationError, match="at most 4096 characters"):
        NamedFrame(name="n" * 5000, pose=np.array([0, 0, 0, 0, 0, 0, 1.0]))
    frame = RoleObject(role="f", pose=np.array([0, 0, 0, 0, 0, 0, 1.0]))
    with pytest.raises(ValidationError, match="at most 64 items"):
        PredictRequest(skill="s", objects=[frame] * 65)
    from shared.messages import MAX_MESSAGE_BYTES, MESSAGE_TYPES

    assert all(0 < cls.MAX_BYTES <= MAX_MESSAGE_BYTES for cls in MESSAGE_TYPES.values())
