"""Fuzzing the codec: whatever arrives, decoding raises DecodeError or returns a valid message.

Why: one exception other than DecodeError escaping ``codec.decode`` kills the thread that was
decoding — a uint8 array sent as a list holding -1 (an ``OverflowError`` from numpy) once
stopped the recorder's subscriber, and with it all recording, while the recorder still said it
was healthy. Every registered message type is encoded from a valid instance
(``tests/shared/factories.py``), then mutated the ways a buggy or hostile sender would: flipped,
cut and inserted bytes; dropped, renamed and added fields; wrong types; out-of-range and huge
numbers; arrays as lists (with -1 in a uint8 array), corrupt array headers; nesting thousands deep;
strict-envelope violations (version "1"); messages over their type's size limit.

Hypothesis is derandomized (the same inputs on every run, no example database), so a failure in
CI reproduces locally.
"""

from __future__ import annotations

import collections
import math
import os
import random
from typing import Any

import msgpack
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared import codec
from shared.messages import MESSAGE_TYPES, Message
from tests.shared.factories import every_message

#: envelopes tried per hypothesis example (cheaper than one example each: the draws dominate)
ROUNDS = 16
EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", 650))  # x ROUNDS = 10,400 mutated envelopes

MESSAGES = every_message()
TYPE_NAMES = sorted(MESSAGES)
BASE = {name: codec.encode(msg, source="fuzz", envelope_id="e") for name, msg in MESSAGES.items()}
_DEEP = "__DEEP_MARKER__"


def _raw_ext(code: int, data: bytes) -> msgpack.ExtType:
    return msgpack.ExtType(code, data)


def unpacked(name: str) -> dict[str, Any]:
    """A fresh, mutable copy of the type's valid envelope (arrays kept as raw extension objects)."""
    obj = msgpack.unpackb(BASE[name], raw=False, ext_hook=_raw_ext, strict_map_key=False)
    assert isinstance(obj, dict)
    return obj


def nodes(obj: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Paths to the values below ``obj`` (map values, a list's first items), the root excluded."""
    out: list[tuple[Any, ...]] = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.append((*path, k))
            out.extend(nodes(v, (*path, k)))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:8]):  # the first few items: lists may have been made huge
            out.append((*path, i))
            out.extend(nodes(v, (*path, i)))
    return out


def get(obj: Any, path: tuple[Any, ...]) -> Any:
    for p in path:
        obj = obj[p]
    return obj


def put(obj: Any, path: tuple[Any, ...], value: Any) -> None:
    get(obj, path[:-1])[path[-1]] = value


# -- hostile values ------------------------------------------------------------------------
INTS = [-1, 0, 1, 255, 256, -129, 2**31, -(2**31) - 1, 2**53 + 1, 2**63 - 1, -(2**63), 2**64 - 1]
FLOATS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-320, -0.0, 1e300, 3.4e39]
STRINGS = ["", "1", "x" * 5000, "\x00", "RobotState", "NaN", "é" * 3, "a/b/../c"]
OPS = [
    "drop", "rename", "add", "retype", "array_list", "ext", "number",
    "envelope", "deep", "long_list", "oversize", "cross_type",
]  # fmt: skip


def hostile(rng: random.Random, depth: int = 0) -> Any:
    """A value of the wrong kind for almost any field: numbers at the edges, strings, bytes,
    None, and small lists/maps of those."""
    r = rng.random()
    if depth < 2 and r < 0.15:
        return [hostile(rng, depth + 1) for _ in range(rng.randint(0, 3))]
    if depth < 2 and r < 0.25:
        return {rng.choice(["k", "", "type", "q", "payload"]): hostile(rng, depth + 1) for _ in range(2)}
    return rng.choice(
        [
            rng.choice(INTS),
            rng.choice(FLOATS),
            rng.randint(-(2**63), 2**64 - 1),
            rng.uniform(-1e6, 1e6),
            rng.choice([True, False, None]),
            rng.choice(STRINGS),
            rng.randbytes(rng.randint(0, 40)),
        ]
    )


def array_as_list(ext: msgpack.ExtType, rng: random.Random) -> Any:
    """The array an extension object holds, as nested lists, with an element made hostile."""
    try:
        arr = codec._ext_hook(ext.code, ext.data)
    except codec.DecodeError:  # corrupted by an earlier mutation: a list of its bytes then
        return list(ext.data)
    values: Any = arr.tolist()
    flat = arr.reshape(-1)
    if flat.size and rng.random() < 0.7:
        bad = rng.choice([-1, 256, 2**63 - 1, -(2**63), 2**64 - 1, 1.5, math.nan, 1e308, "a", None, [1]])
        if arr.ndim == 0:
            values = bad
        else:
            idx = np.unravel_index(rng.randrange(flat.size), arr.shape)
            target = values
            for i in idx[:-1]:
                target = target[int(i)]
            target[int(idx[-1])] = bad
    change = rng.choice(["none", "ragged", "extra", "flat"])
    if change == "ragged" and isinstance(values, list) and values:
        values = [*values, [values[0]]]
    elif change == "extra":
        values = [values, values]
    elif change == "flat":
        values = flat.tolist()
    return values


EXT_HEADERS: list[Any] = [
    ["float64", [10**9]],
    ["float64", [2**62, 2**62]],
    ["float64", [-1]],
    ["float64", [1.5]],
    ["float64", [True]],
    ["float64", [1] * 40],
    ["object", [1]],
    ["<f8", [1]],
    ["uint8", [3]],
    ["float64"],
    "float64",
    None,
    [["float64"], [1]],
]


def corrupt_ext(ext: msgpack.ExtType, rng: random.Random) -> msgpack.ExtType:
    code = rng.choice([ext.code, ext.code, 0, 2, 127])
    if rng.random() < 0.3:  # the real header, a wrong body
        return msgpack.ExtType(
            code, ext.data[: rng.randrange(len(ext.data) + 1)] + rng.randbytes(rng.randint(0, 9))
        )
    return msgpack.ExtType(code, msgpack.packb(rng.choice(EXT_HEADERS)) + rng.randbytes(rng.randint(0, 64)))


def deep_bytes(depth: int, kind: str) -> bytes:
    if kind == "list":
        return b"\x91" * depth + b"\xc0"
    return b"\x81\xa1k" * depth + b"\xc0"


def mutate(name: str, ops: list[str], seed: int) -> tuple[bytes, list[str]]:
    """The type's valid envelope with ``ops`` applied (details from ``seed``), as bytes."""
    rng = random.Random(seed)
    env = unpacked(name)
    done: list[str] = []
    deep: bytes | None = None
    for op in ops:
        paths = nodes(env)
        path = rng.choice(paths) if paths else ()
        parent = get(env, path[:-1]) if path else env
        exts = [p for p in paths if isinstance(get(env, p), msgpack.ExtType)]
        if op == "drop" and isinstance(parent, dict) and path:
            del parent[path[-1]]
        elif op == "rename" and isinstance(parent, dict) and path:
            new = rng.choice([str(path[-1]) + "_", str(path[-1]).upper(), "", "payload", "type"])
            parent[new] = parent.pop(path[-1])
        elif op == "add":
            target = parent if isinstance(parent, dict) else env
            target[rng.choice(["extra", "", "q", "payload", "x" * 100])] = hostile(rng)
        elif op == "retype" and path:
            put(env, path, hostile(rng))
        elif op == "array_list" and exts:
            p = rng.choice(exts)
            put(env, p, array_as_list(get(env, p), rng))
        elif op == "ext" and (exts or path):
            p = rng.choice(exts) if exts else path
            put(env, p, corrupt_ext(get(env, p), rng) if exts else msgpack.ExtType(1, rng.randbytes(20)))
        elif op == "number":
            nums = [p for p in paths if type(get(env, p)) in (int, float)]
            if not nums:
                continue
            put(env, rng.choice(nums), rng.choice(INTS + FLOATS))
        elif op == "envelope":
            field = rng.choice(["version", "type", "id", "created", "source", "payload"])
            env[field] = rng.choice(
                ["1", 1.0, True, -1, 2**40, None, "", "x" * 300, [], {}, b"1", hostile(rng)]
            )
        elif op == "deep" and deep is None:
            deep = deep_bytes(rng.choice([31, 33, 40, 500, 1100, 5000]), rng.choice(["list", "map"]))
            if path:
                put(env, path, _DEEP)
            else:
                env["payload"] = _DEEP
        elif op == "long_list":
            lists = [p for p in paths if isinstance(get(env, p), list)]
            if not lists:
                continue
            p = rng.choice(lists)
            item = get(env, p)[0] if get(env, p) else 0
            # just over the list limits (64 frames, 256 reasons, 1000 objects, ...); long lists of
            # arrays or models only cost the test time
            scalar = not isinstance(item, (dict, list, msgpack.ExtType))
            sizes = [65, 257, 1001, 10_001] if scalar else [65, 257]
            put(env, p, [item] * rng.choice(sizes))
        elif op == "oversize":
            strings = [p for p in paths if isinstance(get(env, p), str)]
            limit = MESSAGE_TYPES[name].MAX_BYTES
            # megabyte strings are slow to build and pack: mostly the 64 KiB types
            if not strings or limit > 1024 * 1024 or (limit > 64 * 1024 and rng.random() < 0.9):
                continue
            put(env, rng.choice(strings), "y" * (limit + 1))
        elif op == "cross_type":
            env["type"] = rng.choice(TYPE_NAMES)
        else:
            continue
        done.append(op)
    data = msgpack.packb(env, use_bin_type=True)
    if deep is not None:
        data = data.replace(msgpack.packb(_DEEP), deep, 1)
        done.append(f"deep{len(deep)}")
    for _ in range(rng.choice([0, 0, 1, 2])):
        if not data:
            break
        i = rng.randrange(len(data))
        byte_op = rng.choice(["flip", "cut", "insert", "dup"])
        if byte_op == "flip":
            data = data[:i] + bytes([data[i] ^ rng.randint(1, 255)]) + data[i + 1 :]
        elif byte_op == "cut":
            data = data[:i]
        elif byte_op == "insert":
            data = data[:i] + rng.randbytes(rng.randint(1, 8)) + data[i:]
        else:
            data = data[:i] + data[i : i + 16] + data[i:]
        done.append(byte_op)
    return data, done


#: one mutated envelope: the type, 1-3 operations, the seed of their details
MUTATION = st.tuples(
    st.sampled_from(TYPE_NAMES),
    st.lists(st.sampled_from(OPS), min_size=1, max_size=3),
    st.integers(0, 2**32 - 1),
)


TRIED: collections.Counter[str] = collections.Counter()
OUTCOMES: collections.Counter[str] = collections.Counter()


def check(name: str, data: bytes, done: list[str]) -> None:
    """Decode as any type and as the expected one: DecodeError or a valid message, nothing else."""
    try:
        try:
            envelope = codec.decode_envelope(data)
        except codec.DecodeError as exc:
            OUTCOMES[exc.kind] += 1
            return
        for expected in (None, MESSAGE_TYPES[name]):
            try:
                msg = codec.message_from_envelope(envelope, expected)
            except codec.DecodeError as exc:
                OUTCOMES[exc.kind] += 1
                continue
            assert isinstance(msg, Message)
            OUTCOMES["valid"] += 1
    except BaseException as exc:  # noqa: BLE001 - the point of the test
        raise AssertionError(
            f"{type(exc).__name__} escaped decoding a mutated {name} ({done}): {exc}\n{data[:300]!r}"
        ) from exc


@settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
@given(st.lists(MUTATION, min_size=ROUNDS, max_size=ROUNDS))
def _fuzz(batch: list[tuple[str, list[str], int]]) -> None:
    for name, ops, seed in batch:
        data, done = mutate(name, ops, seed)
        TRIED[name] += 1
        check(name, data, done)


def test_mutated_envelopes_of_every_type_raise_only_decode_error() -> None:
    TRIED.clear()
    OUTCOMES.clear()
    _fuzz()
    total = sum(TRIED.values())
    print(f"fuzz: {total} mutated envelopes, outcomes {dict(OUTCOMES)}")
    assert total >= 10_000, total
    assert set(TRIED) == set(MESSAGE_TYPES), set(MESSAGE_TYPES) - set(TRIED)
    assert min(TRIED.values()) >= 50, TRIED.most_common()[-3:]
    # the mutations reach every stage, not only the msgpack parser
    assert {"decode", "validation", "type", "oversized"} <= set(OUTCOMES), OUTCOMES


def test_every_type_has_a_valid_factory_that_round_trips() -> None:
    """The fuzzer starts from valid messages: each must decode back to its own type."""
    assert set(MESSAGES) == set(MESSAGE_TYPES)
    for name, data in BASE.items():
        back = codec.decode(data, MESSAGE_TYPES[name])
        assert type(back) is MESSAGE_TYPES[name]
