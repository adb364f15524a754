"""A valid instance of every registered message type, built from its fields (for the fuzz tests).

Built from the pydantic fields rather than written by hand so that a message type added later is
fuzzed too without anyone remembering to add a factory: every optional field is filled (so its
validator is exercised), numbers sit inside their bounds, arrays get their declared dtype and
shape (wildcards become 2).
"""

from __future__ import annotations

import types
import typing
from typing import Any

import annotated_types
import numpy as np
from pydantic import BaseModel, ValidationError

from shared.messages import MESSAGE_TYPES, ArraySpec, Message


def _bounds(metadata: list[Any]) -> tuple[float | None, float | None, bool]:
    lo: float | None = None
    hi: float | None = None
    strict_lo = False
    for m in metadata:
        if isinstance(m, annotated_types.Ge):
            lo = float(m.ge)  # type: ignore[arg-type]
        elif isinstance(m, annotated_types.Gt):
            lo, strict_lo = float(m.gt), True  # type: ignore[arg-type]
        elif isinstance(m, annotated_types.Le):
            hi = float(m.le)  # type: ignore[arg-type]
        elif isinstance(m, annotated_types.Lt):
            hi = float(m.lt)  # type: ignore[arg-type]
    return lo, hi, strict_lo


def _array(spec: ArraySpec) -> np.ndarray:
    shape = tuple(2 if s is None else s for s in (spec.shape or (3,)))
    arr = np.ones(shape, dtype=spec.dtype)
    if shape and shape[-1] == 7 and arr.dtype.kind == "f":  # a pose: unit quaternion
        arr[..., :] = [0.4, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0]
    return arr


def sample(tp: Any, metadata: list[Any] | None = None) -> Any:
    """A valid value of annotation ``tp`` (with pydantic field ``metadata``)."""
    metadata = list(metadata or [])
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        base, *meta = typing.get_args(tp)
        return sample(base, [*meta, *metadata])
    spec = next((m for m in metadata if isinstance(m, ArraySpec)), None)
    if spec is not None:
        return _array(spec)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return sample(args[0], metadata)
    if origin is typing.Literal:
        return typing.get_args(tp)[0]
    if origin is list:
        (item,) = typing.get_args(tp)
        return [sample(item)]
    if origin is tuple:
        return tuple(sample(a) for a in typing.get_args(tp))
    if origin is dict:
        _key, value = typing.get_args(tp)
        return {"k": sample(value)}
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return build(tp)
    if tp is bool:
        return True
    if tp is int:
        lo, hi, strict = _bounds(metadata)
        value = 1 if lo is None else int(lo) + (1 if strict else 0)
        return value if hi is None else min(value, int(hi))
    if tp is float:
        lo, hi, _ = _bounds(metadata)
        lo, hi = (0.0 if lo is None else lo), (lo + 1.0 if hi is None and lo is not None else hi)
        return 0.5 if hi is None else (lo + hi) / 2
    if tp is str:
        return "x"
    if tp is typing.Any:
        return 1
    raise TypeError(f"no sample for {tp!r}")


def build(model: type[BaseModel]) -> Any:
    """A valid instance of ``model`` with every field set.

    A model whose optional fields exclude each other (``GuideRequest``: a wrench *or* a twist)
    cannot have all of them set: then each optional field is left out in turn, and the first
    valid instance is taken (still every other field set)."""
    values = {
        (info.alias or name): sample(info.annotation, info.metadata)
        for name, info in model.model_fields.items()
    }
    try:
        return model.model_validate(values)
    except ValidationError as first:
        for name, info in model.model_fields.items():
            if info.default is None and not info.is_required():
                fewer = {k: v for k, v in values.items() if k != (info.alias or name)}
                try:
                    return model.model_validate(fewer)
                except ValidationError:
                    continue
        raise first


def every_message() -> dict[str, Message]:
    """One valid instance per entry of :data:`MESSAGE_TYPES`."""
    return {name: build(cls) for name, cls in sorted(MESSAGE_TYPES.items())}
