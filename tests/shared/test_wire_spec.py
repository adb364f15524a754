"""``?format=json`` on every queryable, and the committed wire spec kept in step with the models.

The queries here go through a plain Zenoh session (``session.get`` with a selector), not
``Bus.get``, and the answers are read with ``json.loads`` and validated with ``jsonschema``
against the committed ``spec/wire/v1`` files: what a tool that is not this project's code sees.
(tests/deploy/test_bare_zenoh.py does the same against the real services from a process that
imports nothing of this project.)
"""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
import zenoh

from shared import codec
from shared.bus import Bus
from shared.cli import main
from shared.keys import SERVICES, TOPICS, VERBS, Keys
from shared.messages import (
    MESSAGE_TYPES,
    CameraImage,
    CaptureRequest,
    DataReply,
    Empty,
    Event,
    HealthReply,
    PredictRequest,
    Reply,
    Scene,
    SceneObject,
    SceneReply,
)
from shared.wire_spec import REGENERATE, SPEC_DIR, build_spec, compare_spec

REPO = Path(__file__).resolve().parents[2]
HINT = f"spec/wire/v1 is out of step with shared/messages.py or shared/keys.py; regenerate: {REGENERATE}"


def schema(type_name: str) -> dict[str, Any]:
    """The committed schema file of a type (not the generator: what a tool would read)."""
    return json.loads((SPEC_DIR / "messages" / f"{type_name}.json").read_text())


def validate(doc: Any, type_name: str) -> None:
    jsonschema.Draft202012Validator(schema(type_name)).validate(doc)


# -- the committed spec ---------------------------------------------------------------------------


def test_committed_spec_is_in_step_with_the_models() -> None:
    diffs = compare_spec(SPEC_DIR)
    assert diffs == [], HINT + "\n" + "\n".join(diffs)


def test_every_schema_file_is_a_valid_draft_2020_12_schema() -> None:
    files = sorted((SPEC_DIR / "messages").glob("*.json"))
    assert {p.stem for p in files} == set(MESSAGE_TYPES)
    for path in files:
        jsonschema.Draft202012Validator.check_schema(json.loads(path.read_text()))


def test_the_index_names_every_type_with_its_version_and_every_key() -> None:
    index = json.loads((SPEC_DIR / "index.json").read_text())
    assert index["spec_version"] == 1 and index["profile"] == "skillweave-json/1"
    assert set(index["messages"]) == set(MESSAGE_TYPES)
    for name, cls in MESSAGE_TYPES.items():
        entry = index["messages"][name]
        assert entry["version"] == cls.VERSION and cls.VERSION in entry["accepts"], name
        assert (SPEC_DIR / entry["schema"]).is_file(), name
    listed = {row["key"] for row in index["keys"]}
    # every key the registry can build (a new Keys property without a TOPICS/VERBS row fails)
    k = Keys("{robot_id}")
    props = [n for n, v in vars(Keys).items() if isinstance(v, property)]
    for name in props:
        if name in ("all", "alive_all", "events_all"):
            continue
        assert getattr(k, name) in listed, f"Keys.{name} ({getattr(k, name)}) carries nothing in keys.py"
    assert k.status("{service}") in listed and k.health("{service}") in listed
    events = {n for n, c in MESSAGE_TYPES.items() if issubclass(c, Event)}
    assert {k.event(n) for n in events} <= listed
    by_key = {row["key"]: row for row in index["keys"]}
    assert by_key[k.robot_state]["publishes"] == "RobotState"
    assert by_key[k.robot_state]["verb"]["reply"] == "StateReply"
    assert by_key[k.perception_capture]["verb"] == {
        "request": "CaptureRequest",
        "reply": "SceneReply",
        "timeout_s": 10.0,
    }


def test_the_key_registry_agrees_with_the_services_code() -> None:
    """The request type of every verb as the services declare it (``bus.queryable(k.X, T, ...)``)."""
    k = Keys("x")
    declared: dict[str, str] = {}
    pattern = re.compile(r"\.queryable\(\s*(?:self\.)?(?:bus\.)?(?:keys|k)\.(\w+),\s*(\w+)")
    for path in (REPO / "services").rglob("*.py"):
        for prop, type_name in pattern.findall(path.read_text()):
            key = getattr(k, prop)
            declared[key.split("/", 2)[2].replace("/", ".", 1)] = type_name
    assert {"robot.state", "perception.capture", "skills.list"} <= set(declared)
    assert declared == {name: req for name, (req, _reply) in VERBS.items() if not name.startswith("*")}
    for name, (request, reply) in VERBS.items():
        assert request in MESSAGE_TYPES and not issubclass(MESSAGE_TYPES[request], (Reply, Event)), name
        assert reply in MESSAGE_TYPES and issubclass(MESSAGE_TYPES[reply], Reply), name
    for name, type_name in TOPICS.items():
        cls = MESSAGE_TYPES[type_name]
        assert not issubclass(cls, (Reply, Event)), name
    assert set(SERVICES) >= {"robot", "perception", "skills", "agent", "recorder"}


def test_bus_spec_writes_the_committed_files_and_check_finds_a_change(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "spec"
    assert main(["bus", "spec", "--out", str(out)]) == 0
    for rel, text in build_spec().items():
        assert (out / rel).read_text() == (SPEC_DIR / rel).read_text() == text, rel
    assert main(["bus", "spec", "--out", str(out), "--check"]) == 0
    capsys.readouterr()
    (out / "messages" / "RobotState.json").write_text("{}\n")
    (out / "messages" / "Gone.json").write_text("{}\n")
    (out / "index.json").unlink()
    assert main(["bus", "spec", "--out", str(out), "--check"]) == 1
    err = capsys.readouterr().err
    assert "differs: messages/RobotState.json" in err and "stale" in err and "missing: index.json" in err
    assert "skillweave bus spec" in err
    assert main(["bus", "spec", "--out", str(out)]) == 0
    assert not (out / "messages" / "Gone.json").exists() and compare_spec(out) == []


# -- ?format=json -----------------------------------------------------------------------------------


def _image() -> CameraImage:
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.4, 1.5, (4, 5)).astype(np.float32)
    depth[1, 2] = np.nan  # no return
    return CameraImage(
        stamp=12.5,
        rgb=rng.integers(0, 256, (4, 5, 3), dtype=np.uint8),
        depth=depth,
        intrinsics=np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]),
        camera_pose=np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0]),
    )


class Server:
    """A Bus serving capture-like verbs in this process; records the requests its handlers got."""

    def __init__(self, robot_id: str) -> None:
        self.requests: list[Any] = []
        self.image = _image()
        pose = np.array([0.5, 0.0, 0.1, 0, 0, 0, 1.0])
        self.obj = SceneObject(
            name="mug", object_class="mug", pose=pose, size=np.ones(3) * 0.1, confidence=0.9
        )
        self.bus = Bus("perception", robot_id, status_period=None)
        self.bus.queryable(self.bus.keys.perception_capture, CaptureRequest, self._capture)
        self.bus.queryable(self.bus.keys.skills_predict, PredictRequest, self._record)
        self.bus.queryable(self.bus.keys.skills_check_compat, Empty, self._bytes_inside)

    def _capture(self, req: CaptureRequest) -> SceneReply:
        self.requests.append(req)
        scene = Scene(stamp=12.5, objects=[self.obj], camera_pose=self.image.camera_pose)
        return SceneReply(scene=scene, image=self.image if req.include_image else None)

    def _record(self, req: PredictRequest) -> Reply:
        self.requests.append(req)
        return Reply()

    def _bytes_inside(self, _req: Empty) -> DataReply:
        return DataReply(data={"blob": b"\x00\x01"})  # fine in msgpack, no JSON form


@pytest.fixture
def server(robot_id: str) -> Iterator[Server]:
    s = Server(robot_id)
    try:
        yield s
    finally:
        s.bus.close()


@pytest.fixture
def session(server: Server) -> Iterator[zenoh.Session]:
    """A plain Zenoh session (a peer of the default mesh), as a tool would open one."""
    with Bus("cli", server.bus.keys.robot_id, liveliness=False, status_period=None, health=False) as b:
        yield b.session


def ask(session: zenoh.Session, selector: str, payload: bytes | None = None) -> zenoh.Reply:
    kwargs: dict[str, Any] = {"timeout": 10.0}
    if payload is not None:
        kwargs["payload"] = payload
    replies = list(session.get(selector, **kwargs))
    assert len(replies) == 1, f"{selector}: {len(replies)} replies"
    return replies[0]


def ask_json(session: zenoh.Session, selector: str, payload: bytes | None = None) -> dict[str, Any]:
    r = ask(session, selector, payload)
    assert r.ok is not None, r.err.payload.to_bytes() if r.err else None
    assert str(r.ok.encoding) == "application/json"
    doc = json.loads(r.ok.payload.to_bytes())  # only json: no msgpack, no extension types
    assert isinstance(doc, dict)
    return doc


def test_format_json_answers_plain_json_that_matches_the_spec_and_the_values(
    server: Server, session: zenoh.Session
) -> None:
    key = server.bus.keys.perception_capture
    doc = ask_json(session, key + "?format=json")  # empty payload: the request's defaults
    validate(doc, "SceneReply")
    assert server.requests[-1] == CaptureRequest(include_image=False)
    assert doc["type"] == "SceneReply" and doc["version"] == 1 and doc["source"] == "perception"
    assert doc["payload"]["ok"] is True and doc["payload"]["image"] is None
    (obj,) = doc["payload"]["scene"]["objects"]
    assert obj["pose"] == {"dtype": "float64", "shape": [7], "data": [0.5, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0]}

    doc = ask_json(session, key + "?format=json", b'{"include_image": true}')  # the payload's fields
    validate(doc, "SceneReply")
    assert server.requests[-1] == CaptureRequest(include_image=True)
    img = doc["payload"]["image"]
    assert img["rgb"]["dtype"] == "uint8" and img["rgb"]["shape"] == [4, 5, 3]
    assert np.array_equal(np.array(img["rgb"]["data"], dtype=np.uint8), server.image.rgb)
    depth = img["depth"]
    assert depth["dtype"] == "float32" and depth["data"][1][2] is None  # NaN as null
    got = np.array([[np.nan if v is None else v for v in row] for row in depth["data"]], dtype=np.float32)
    assert server.image.depth is not None
    assert np.array_equal(got, server.image.depth, equal_nan=True)  # float32 values exactly
    assert np.array_equal(np.array(img["intrinsics"]["data"]), server.image.intrinsics)

    # the same through the whole envelope as JSON, and the format's name is not case-sensitive
    env = {"type": "CaptureRequest", "version": 1, "payload": {"include_image": False}}
    doc = ask_json(session, key + "?format=JSON", json.dumps(env).encode())
    assert doc["payload"]["image"] is None and server.requests[-1] == CaptureRequest()

    # without the parameter (or format=msgpack) nothing changed: msgpack with the array extension
    for selector in (key, key + "?format=msgpack"):
        r = ask(session, selector, codec.encode(CaptureRequest(include_image=True)))
        assert r.ok is not None and str(r.ok.encoding) == codec.ENCODING
        reply = codec.decode(r.ok.payload.to_bytes(), SceneReply)
        assert reply.image is not None and np.array_equal(reply.image.rgb, server.image.rgb)
    with pytest.raises(ValueError):  # JSONDecodeError or UnicodeDecodeError: not JSON
        json.loads(ask(session, key).ok.payload.to_bytes())  # type: ignore[union-attr]
    got_reply = server.bus.get(key, CaptureRequest(), SceneReply)  # Bus.get unchanged
    assert got_reply.scene is not None and len(got_reply.scene.objects) == 1


def test_every_bus_queryable_answers_json_the_health_verb_too(server: Server, session: zenoh.Session) -> None:
    doc = ask_json(session, server.bus.keys.health("perception") + "?format=json")
    validate(doc, "HealthReply")
    assert doc["payload"]["status"]["service"] == "perception" and doc["payload"]["status"]["healthy"]
    status = HealthReply.model_validate(doc["payload"]).status
    assert status is not None and status.ready


def test_json_requests_are_validated_as_strictly_as_msgpack_ones(
    server: Server, session: zenoh.Session
) -> None:
    """Each bad JSON request gets a JSON error reply; the handler never sees it; all are counted."""
    key = server.bus.keys.skills_predict + "?format=json"
    pose = [0.5, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0]
    frame: dict[str, Any] = {"role": "box", "pose": pose}
    good = {"skill": "SkillX", "objects": [frame]}
    doc = ask_json(session, key, json.dumps(good).encode())
    assert doc["payload"] == {"ok": True, "error": None}
    req = server.requests[-1]
    assert isinstance(req, PredictRequest) and req.skill == "SkillX" and req.n_points is None
    assert [f.role for f in req.objects] == ["box"] and np.array_equal(req.objects[0].pose, pose)
    # an array object {"dtype", "shape", "data"} is read too (as a JSON answer writes it)
    arr = {"dtype": "float64", "shape": [7], "data": pose}
    ask_json(session, key, json.dumps({"skill": "SkillX", "objects": [{"role": "b", "pose": arr}]}).encode())
    assert np.array_equal(server.requests[-1].objects[0].pose, pose)
    n_ok = len(server.requests)
    invalid_before = server.bus.counters.invalid

    deep: Any = 0
    for _ in range(40):
        deep = [deep]
    bad = {
        "not json": b"{not json",
        "not utf-8": b"\xff\xfe",
        "not an object": b"[1, 2]",
        "missing field": json.dumps({"skill": "SkillX"}).encode(),
        "unknown field": json.dumps({**good, "speed": 2}).encode(),
        "wrong type": json.dumps({**good, "n_points": "many"}).encode(),
        "NaN in a pose": json.dumps(
            {"skill": "S", "objects": [{**frame, "pose": [float("nan")] * 7}]}
        ).encode(),
        "infinity (1e400)": json.dumps(
            {"skill": "S", "objects": [{"role": "b", "pose": [1e400] * 7}]}
        ).encode(),
        "short pose": json.dumps({"skill": "S", "objects": [{"role": "b", "pose": [0.0] * 6}]}).encode(),
        "too many frames": json.dumps({"skill": "S", "objects": [frame] * 65}).encode(),
        "nested 40 deep": json.dumps({"skill": "S", "objects": deep}).encode(),
        "another type": json.dumps(
            {"type": "ModeRequest", "version": 1, "payload": {"mode": "hold"}}
        ).encode(),
        "version as a string": json.dumps(
            {"type": "PredictRequest", "version": "1", "payload": good}
        ).encode(),
        "future version": json.dumps({"type": "PredictRequest", "version": 99, "payload": good}).encode(),
        "bad array object": json.dumps(
            {"skill": "S", "objects": [{"role": "b", "pose": {**arr, "shape": [8]}}]}
        ).encode(),
    }
    for what, payload in bad.items():
        doc = ask_json(session, key, payload)
        validate(doc, "Reply")
        assert doc["payload"]["ok"] is False, what
        assert doc["payload"]["error"].startswith("invalid request"), (what, doc["payload"]["error"])
    assert len(server.requests) == n_ok, "a handler saw an invalid request"
    assert server.bus.counters.invalid - invalid_before == len(bad)


def test_an_unknown_format_gets_a_clear_error_reply(server: Server, session: zenoh.Session) -> None:
    n = len(server.requests)
    r = ask(session, server.bus.keys.perception_capture + "?format=xml")
    assert r.ok is None and r.err is not None
    text = r.err.payload.to_bytes().decode()
    assert "unknown format 'xml'" in text and "format=json" in text and "format=msgpack" in text
    assert str(r.err.encoding) == "text/plain"
    assert len(server.requests) == n  # the handler did not run
    # and Bus.get sees it as a RemoteError with that text, not a timeout
    from shared.bus import RemoteError

    with pytest.raises(RemoteError, match="unknown format"):
        server.bus.get(server.bus.keys.perception_capture + "?format=yaml", CaptureRequest(), SceneReply)


def test_a_reply_with_no_json_form_answers_an_error_in_json(server: Server, session: zenoh.Session) -> None:
    key = server.bus.keys.skills_check_compat
    assert server.bus.get(key, Empty(), DataReply).data == {"blob": b"\x00\x01"}  # msgpack: fine
    doc = ask_json(session, key + "?format=json")
    validate(doc, "Reply")
    assert doc["payload"]["ok"] is False
    assert "could not be sent as JSON" in doc["payload"]["error"] and "bytes" in doc["payload"]["error"]


def test_a_json_query_and_a_msgpack_query_at_once_each_get_their_format(
    server: Server, session: zenoh.Session
) -> None:
    """The format is per query, not per queryable (one worker answers both kinds in turn)."""
    key = server.bus.keys.perception_capture
    results: dict[str, str] = {}

    def one(name: str, selector: str) -> None:
        r = ask(session, selector)
        assert r.ok is not None
        results[name] = str(r.ok.encoding)

    threads = [
        threading.Thread(target=one, args=(f"{fmt}{i}", key + ("?format=json" if fmt == "json" else "")))
        for i in range(5)
        for fmt in ("json", "msgpack")
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert {n: e for n, e in results.items() if n.startswith("json")} == {
        f"json{i}": "application/json" for i in range(5)
    }
    assert {n: e for n, e in results.items() if n.startswith("msgpack")} == {
        f"msgpack{i}": codec.ENCODING for i in range(5)
    }
