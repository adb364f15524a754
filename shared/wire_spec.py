"""The machine-readable wire spec: ``spec/wire/v1/`` (JSON Schema per message type + an index).

Why: the design names other tools (a dashboard, a script in another language, ``z_get``) as
users of the bus, and they can only talk to it if what travels is written down somewhere other
than in this project's Python. The spec is generated from the pydantic models
(:mod:`shared.messages`, through :mod:`shared.wire_schema`) and the key registry
(:data:`shared.keys.TOPICS`, :data:`shared.keys.VERBS`, :data:`shared.keys.TIMEOUTS`), committed,
and tests/shared/test_wire_spec.py regenerates it and compares, so it cannot drift from the code.
Regenerate with ``skillweave bus spec`` (``--check`` only compares).

Layout (``v1`` is the version of the envelope and array layout, profile
:data:`shared.wire_schema.PROFILE`; each message type has its own ``VERSION`` in the index):

- ``index.json``: the envelope, the two encodings (msgpack on the bus, JSON for
  ``?format=json``), every message type (version, accepted versions, kind, size limit, schema
  file) and every key (what is published on it, what its verb takes and answers, its timeout);
- ``messages/<TYPE>.json``: JSON Schema (draft 2020-12) of the whole envelope of one type as a
  JSON answer carries it (``arrays="lists"``: ``{"dtype", "shape", "data": nested lists}``).
  Request types' schemas leave out ``required`` for fields with defaults (a tool may omit them).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from shared import codec, keys, wire_schema
from shared.messages import MESSAGE_TYPES, Event, Message, Reply

__all__ = ["SPEC_DIR", "SPEC_VERSION", "build_spec", "compare_spec", "key_registry", "write_spec"]

SPEC_VERSION = 1
SPEC_DIR = Path(__file__).resolve().parents[1] / "spec" / "wire" / f"v{SPEC_VERSION}"
REGENERATE = "skillweave bus spec  (or: python -m shared.cli bus spec)"

_KEY = "sw/{robot_id}/"


def _request_types() -> set[str]:
    return {req for req, _reply in keys.VERBS.values()}


def kind_of(cls: type[Message]) -> str:
    """``event``, ``reply``, ``request`` (some verb takes it) or ``message`` (a published stream)."""
    if issubclass(cls, Event):
        return "event"
    if issubclass(cls, Reply):
        return "reply"
    if cls.TYPE in _request_types():
        return "request"
    return "message"


def _key_of(name: str) -> str:
    service, topic = name.split(".", 1)
    return _KEY + ("{service}" if service == "*" else service) + "/" + topic


def key_registry() -> list[dict[str, Any]]:
    """Every key: ``{"key", "publishes"?, "verb"?: {"request", "reply", "timeout_s"}}``.

    ``{robot_id}`` is the robot id (``arm0``); ``{service}`` one of ``services``."""
    rows: dict[str, dict[str, Any]] = {}
    for name, type_name in keys.TOPICS.items():
        rows.setdefault(name, {"key": _key_of(name)})["publishes"] = type_name
    for name, (request, reply) in keys.VERBS.items():
        rows.setdefault(name, {"key": _key_of(name)})["verb"] = {
            "request": request,
            "reply": reply,
            "timeout_s": keys.timeout(name),
        }
    for name, row in rows.items():
        if name.startswith("*."):
            row["services"] = list(keys.SERVICES)
    for type_name, cls in MESSAGE_TYPES.items():
        if issubclass(cls, Event):
            rows[f"events.{type_name}"] = {"key": _KEY + f"events/{type_name}", "publishes": type_name}
    return [rows[name] for name in sorted(rows)]


def _index() -> dict[str, Any]:
    messages = {
        name: {
            "version": cls.VERSION,
            "accepts": sorted({cls.VERSION, *cls.ACCEPTS}),
            "kind": kind_of(cls),
            "max_bytes": cls.MAX_BYTES,
            "schema": f"messages/{name}.json",
        }
        for name, cls in sorted(MESSAGE_TYPES.items())
    }
    return {
        "$comment": f"generated from shared/messages.py and shared/keys.py; do not edit: {REGENERATE}",
        "spec_version": SPEC_VERSION,
        "profile": wire_schema.PROFILE,
        "json_schema": wire_schema.SCHEMA_DIALECT,
        "envelope": {
            "type": "message type name (a key of 'messages')",
            "version": "integer: the message type's version; a receiver accepts those in 'accepts'",
            "id": "string, unique per message",
            "created": "number: unix seconds at the sender",
            "source": "string: the sending service",
            "payload": "object: the message's fields, every field present",
        },
        "encodings": {
            "msgpack": {
                "zenoh_encoding": codec.ENCODING,
                "selector": "default (or ?format=msgpack): what every publication and reply uses",
                "body": "a msgpack map: the envelope",
                "array": (
                    "msgpack extension type 1: msgpack [dtype name, shape list] followed by the raw "
                    "values in C order, little-endian (the byte order of every supported machine)"
                ),
            },
            "json": {
                "zenoh_encoding": "application/json",
                "selector": "?format=json on any verb, e.g. sw/arm0/skills/list?format=json",
                "body": "a JSON object: the envelope; schema: messages/<type>.json",
                "array": (
                    'an object {"dtype": "float64", "shape": [7], "data": [...]}: data as nested '
                    "lists (row-major, as numpy's tolist()), null for NaN or infinity"
                ),
            },
        },
        "verbs": {
            "request": (
                "msgpack: the request's envelope. With ?format=json: empty (every field its default), "
                "the request's payload object (fields with defaults may be left out), or its whole "
                "envelope; validated as strictly as msgpack (types, ranges, size limit)"
            ),
            "reply": (
                "a Reply or subclass: {ok, error, ...}; on failure ok is false and error says why, "
                "as the verb's reply type or a plain Reply"
            ),
            "unknown_format": "a Zenoh error reply (text/plain) naming the formats",
            "nobody_serves": "no reply at all (the query ends empty)",
        },
        "recordings": (
            "MCAP files carry the same envelopes as JSON with the schema of each channel embedded "
            "(profile skillweave-json/1: float64 arrays as nested lists, other dtypes as base64 "
            "of the little-endian C-order bytes); see docs/foundation.md"
        ),
        "messages": messages,
        "keys": key_registry(),
    }


def _dump(doc: Any) -> str:
    return json.dumps(doc, indent=2, ensure_ascii=False) + "\n"


def build_spec() -> dict[str, str]:
    """``{relative path: file text}`` of the whole spec, from the models as they are now."""
    files = {"index.json": _dump(_index())}
    for name, cls in sorted(MESSAGE_TYPES.items()):
        schema = wire_schema.envelope_json_schema(cls, arrays="lists", all_required=kind_of(cls) != "request")
        schema = {
            "$schema": schema.pop("$schema"),
            "$comment": f"skillweave wire spec v{SPEC_VERSION}, {name} version {cls.VERSION}; "
            f"generated, do not edit: {REGENERATE}",
            **schema,
        }
        files[f"messages/{name}.json"] = _dump(schema)
    return files


def _existing(folder: Path) -> set[str]:
    if not folder.is_dir():
        return set()
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*.json") if p.is_file()}


def compare_spec(folder: Path = SPEC_DIR) -> list[str]:
    """What differs between ``folder`` and the spec the models give now (empty: in step)."""
    want = build_spec()
    have = _existing(folder)
    out = [f"missing: {rel}" for rel in sorted(set(want) - have)]
    out += [f"stale (no such message type): {rel}" for rel in sorted(have - set(want))]
    for rel in sorted(set(want) & have):
        if (folder / rel).read_text(encoding="utf-8") != want[rel]:
            out.append(f"differs: {rel}")
    return out


def write_spec(folder: Path = SPEC_DIR) -> list[str]:
    """Write the spec into ``folder``; files of types that no longer exist are removed.
    Returns the relative paths written or removed (nothing for files already in step)."""
    want = build_spec()
    changed = []
    for rel in sorted(_existing(folder) - set(want)):
        (folder / rel).unlink()
        changed.append(rel)
    for rel, text in want.items():
        path = folder / rel
        if path.is_file() and path.read_text(encoding="utf-8") == text:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        changed.append(rel)
    return changed
