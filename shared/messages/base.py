"""The base of every bus message: numpy array fields, :class:`Message` / :class:`Event` /
:class:`Envelope`, the type registry (:data:`MESSAGE_TYPES`), and the pieces other messages share."""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable
from typing import Annotated, Any, ClassVar, Literal, TypeAlias

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, GetCoreSchemaHandler, GetJsonSchemaHandler
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema, core_schema

# ---------------------------------------------------------------------------------------
# numpy arrays as pydantic fields
# ---------------------------------------------------------------------------------------

#: Upper bound on elements of one array field (a 640x480x3 image is 921,600).
MAX_ARRAY_ELEMENTS = 8_000_000

#: Largest encoded message of any type (64 MiB); each type has its own, smaller ``MAX_BYTES``.
MAX_MESSAGE_BYTES = 64 * 1024 * 1024

#: Size limits. Every string field is at most ``MAX_STR`` characters (long enough for any path)
#: unless it says otherwise; free text has its own limits below. Together with the list lengths
#: and each type's ``MAX_BYTES`` they bound what one message can make a receiver (and the
#: recorder, which keeps everything) hold.
MAX_STR = 4096
MAX_TEXT = 16_000  # a chat message, an error text
MAX_REASON = 4000  # why something stopped or was refused
MAX_YAML = 256 * 1024  # a skill schema
KiB, MiB = 1024, 1024 * 1024


Shape = tuple[int | None, ...]


def _array_validator(dtype: str, shape: Shape | None, finite: bool) -> Callable[[Any], np.ndarray]:
    np_dtype = np.dtype(dtype)

    def validate(value: Any) -> np.ndarray:
        # pydantic turns only ValueError (and AssertionError) into a ValidationError; numpy raises
        # OverflowError (a uint8 list holding -1), TypeError, MemoryError or RecursionError (a list
        # nested deeper than numpy can follow) on hostile input, and any of those escaping here
        # would escape the codec too and kill whatever thread was decoding.
        try:
            arr = _to_array(value, np_dtype)
        except ValueError:
            raise
        except Exception as exc:  # noqa: BLE001 - every conversion failure is a validation error
            raise ValueError(f"expected an array of {np_dtype}: {type(exc).__name__}: {exc}") from None
        if shape is not None:
            wrong = arr.ndim != len(shape) or any(
                s is not None and s != a for s, a in zip(shape, arr.shape, strict=False)
            )
            if wrong:
                want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
                raise ValueError(f"array of shape {arr.shape} where {want} is expected")
        if finite and np_dtype.kind == "f" and not np.all(np.isfinite(arr)):
            raise ValueError("array contains NaN or infinite values")
        return arr

    return validate


def _to_array(value: Any, np_dtype: np.dtype[Any]) -> np.ndarray:
    """``value`` (an ndarray, or nested lists as JSON or a hand-written sender gives) as an array
    of ``np_dtype``, refusing what would change values: floats into integers, integers out of the
    target's range (numpy would wrap -1 to 255 for an ndarray and raise OverflowError for a list),
    anything that is not a number."""
    if isinstance(value, np.ndarray):
        src = value
    else:
        if not isinstance(value, (list, tuple, int, float, bool, np.generic)):
            raise ValueError(f"expected an array of {np_dtype}, got {type(value).__name__}")
        src = np.asarray(value)  # dtype inferred: ints stay ints, so the range check below sees them
    if src.size > MAX_ARRAY_ELEMENTS:
        raise ValueError(f"array of {src.size} elements exceeds the limit {MAX_ARRAY_ELEMENTS}")
    if src.dtype == np_dtype:
        return src
    kind = src.dtype.kind
    if kind not in "biuf":
        raise ValueError(f"array of {src.dtype} where {np_dtype} is expected (elements must be numbers)")
    if np_dtype.kind in "iub":
        if kind == "f":
            raise ValueError(f"array of dtype {src.dtype} where {np_dtype} is expected")
        if src.size:
            lo, hi = (0, 1) if np_dtype.kind == "b" else (np.iinfo(np_dtype).min, np.iinfo(np_dtype).max)
            if int(src.min()) < lo or int(src.max()) > hi:
                raise ValueError(f"values {int(src.min())}..{int(src.max())} do not fit {np_dtype}")
    with np.errstate(over="ignore", invalid="ignore"):  # float64 -> float32 overflow: inf, caught as such
        return src.astype(np_dtype)


class ArraySpec:
    """pydantic metadata for a numpy-array field: ``q: Annotated[np.ndarray, ArraySpec("float64", (7,))]``.

    Lists are accepted and converted; JSON serialisation gives nested lists; msgpack keeps
    the raw bytes (the codec handles ``np.ndarray``). ``None`` in ``shape`` is a wildcard.
    """

    def __init__(
        self, dtype: str = "float64", shape: tuple[int | None, ...] | None = None, finite: bool = True
    ) -> None:
        self.dtype, self.shape, self.finite = dtype, shape, finite
        self._validate = _array_validator(dtype, shape, finite)

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> CoreSchema:
        return core_schema.no_info_plain_validator_function(
            self._validate,
            serialization=core_schema.plain_serializer_function_ser_schema(
                lambda a: a.tolist(), when_used="json"
            ),
        )

    def __get_pydantic_json_schema__(
        self, schema: CoreSchema, handler: GetJsonSchemaHandler
    ) -> JsonSchemaValue:
        return {"type": "array", "description": f"ndarray dtype={self.dtype} shape={self.shape}"}


def bus_model_config(**extra: Any) -> ConfigDict:
    """Config of every model on the bus: unknown fields, NaN/inf and over-long strings are errors."""
    conf = ConfigDict(
        extra="forbid", allow_inf_nan=False, arbitrary_types_allowed=True, str_max_length=MAX_STR
    )
    conf.update(extra)  # type: ignore[typeddict-item]
    return conf


def Array(dtype: str = "float64", shape: tuple[int | None, ...] | None = None, finite: bool = True) -> Any:
    """The same field type built at run time (for code that makes models dynamically)."""
    return Annotated[np.ndarray, ArraySpec(dtype, shape, finite)]


PoseArray: TypeAlias = Annotated[np.ndarray, ArraySpec("float64", (7,))]  # [x, y, z, qx, qy, qz, qw]

# ---------------------------------------------------------------------------------------
# Base classes and the registry
# ---------------------------------------------------------------------------------------

MESSAGE_TYPES: dict[str, type[Message]] = {}


class Message(BaseModel):
    """Base of every bus payload.

    ``MAX_BYTES`` is the largest encoded envelope of this type: :func:`shared.codec.encode`
    refuses to send a bigger one and :func:`shared.codec.decode` refuses to accept one, so one
    sender cannot make every receiver (and the recorder) hold megabytes of chat text. Types that
    carry bulk data (images, trajectories, demonstrations, episode reads) raise it.
    """

    model_config = bus_model_config(frozen=False)

    TYPE: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1
    #: Older versions the decoder still accepts for this type.
    ACCEPTS: ClassVar[tuple[int, ...]] = ()
    #: Largest encoded message (envelope included) of this type, bytes.
    MAX_BYTES: ClassVar[int] = 1 * MiB

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        if not 0 < cls.MAX_BYTES <= MAX_MESSAGE_BYTES:
            raise TypeError(f"{cls.__name__}.MAX_BYTES must be in 1..{MAX_MESSAGE_BYTES}")
        name = cls.__dict__.get("TYPE") or ""
        if name:
            if name in MESSAGE_TYPES and MESSAGE_TYPES[name] is not cls:
                raise TypeError(f"message type {name!r} registered twice")
            MESSAGE_TYPES[name] = cls


class Event(Message):
    """A fact for the event log; published on ``Keys.event(TYPE)``."""


class Envelope(BaseModel):
    """What travels on the wire around every payload.

    Strict: the version must be an integer (not ``"1"``, not ``True``), the type and id strings,
    ``created`` a finite number. A lax envelope would let two senders mean different things by
    the same bytes, and the recorder would keep the ambiguity forever.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

    type: str = Field(min_length=1, max_length=128)
    version: int = Field(ge=0, le=2**31 - 1)
    id: str = Field(default_factory=lambda: uuid.uuid4().hex, max_length=256)
    created: float = Field(default_factory=time.time)  # unix seconds at the sender
    source: str = Field(default="", max_length=256)
    payload: dict[str, Any]


class Reply(Message):
    """Every queryable answers with a Reply (or a subclass): ``{ok, error, ...}``."""

    TYPE: ClassVar[str] = "Reply"
    ok: bool = True
    error: str | None = Field(default=None, max_length=MAX_TEXT)


class Empty(Message):
    """A request with no arguments."""

    TYPE: ClassVar[str] = "Empty"


# ---------------------------------------------------------------------------------------
# Shared pieces
# ---------------------------------------------------------------------------------------


#: A list of task frames (one per object of a skill) is at most this long.
MAX_FRAMES = 64
#: A scene holds at most this many objects.
MAX_OBJECTS = 1000


class NamedFrame(BaseModel):
    model_config = bus_model_config()
    name: str
    pose: PoseArray


class SceneObject(BaseModel):
    """One object as perception (or a declaration, or the simulator) reports it, in the base frame."""

    model_config = bus_model_config()
    name: str  # unique in the scene, e.g. "cracker_box" or "master_chef_can_2"
    object_class: str  # catalogue name (shared/objects.py) or "unknown"
    pose: PoseArray
    size: Annotated[np.ndarray, ArraySpec("float64", (3,))]  # bounding box extents (m) in the object frame
    confidence: float = Field(ge=0.0, le=1.0)
    symmetry: str = "none"  # "none" | "cylindrical" | ...
    source: Literal["detected", "declared", "ground_truth"] = "detected"
    yaw_known: bool = True  # False e.g. for a mug whose handle is hidden


class ToolCall(BaseModel):
    model_config = bus_model_config()
    name: str
    arguments: dict[str, Any] = Field(default_factory=dict, max_length=256)
