"""One judge of every task: predicates over the objects' true poses after a run (pure numpy).

Why one: the teacher, the demo's main job and eval each had their own success judge, with their
own numbers. Now a task file (shared.tasks) lists predicates from the small vocabulary below with
their tolerances, per caller (``success: {demonstration, eval, live}``), and this module judges
them. It imports no simulator: the caller hands it the true poses at the start and after the run,
a :class:`Tracker` that watched the run (largest lift, largest tilt, tilt while over a container),
and physics-only evidence as measured facts (``contacts``: the number of contacts between two
geom prefixes; ``facts``: named numbers from a built-in measurement).

Vocabulary (``PREDICATES``; lengths m, angles degrees, bounds strict):

- ``lifted {object, min}`` — the object rose more than ``min`` above its start height.
- ``resting_on {object, support, max_dz, max_dxy}`` — its bottom on ``support``'s top (|dz|) and
  centred on it (dxy). (Not ``on``: YAML reads that key as ``true``.)
- ``upright {object, max_deg}`` — its z axis less than ``max_deg`` from vertical after the run.
- ``tilted {object, min_deg}`` — it tilted past ``min_deg`` at some time during the run.
- ``tilted_over {object, over, min_deg, radius}`` — it tilted past ``min_deg`` while its centre
  was within ``radius`` of ``over``'s vertical axis (``over`` where it stood at the start).
- ``not_moved {object, max}`` — it ends less than ``max`` (horizontally) from where it started.
- ``above {object, min_z}`` — its frame origin ends above ``min_z`` (not fallen off the table).
- ``over {object, target, max_dxy}`` — its centre ends within ``max_dxy`` of ``target``'s axis.
- ``inside {object, container, margin}`` — its centre ends inside the container's cylinder.
- ``seated_in {object, in, seat, point, max_offset, max_axis_deg, axis}`` — the object's point
  ``point`` (its frame) within ``max_offset`` of ``seat`` (``in``'s frame), its z axis within
  ``max_axis_deg`` of ``in``'s ``axis`` (either direction).
- ``touching {object, other, min}`` — at least ``min`` physics contacts between the two (measured).
- ``fact {name, min, max, scale, unit}`` — a measured number inside its bounds.

Every predicate takes an optional ``label`` (how the detail names it) so that the detail reads
as a person would say it ("on the can: dz -0.4 mm, dxy 3.6 mm").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared import objects as catalogue
from shared.geometry import quat_to_matrix

FloatArray = NDArray[np.float64]


def tilt_deg(R: ArrayLike) -> float:
    """Degrees between a rotation's z axis and the vertical."""
    return float(np.degrees(np.arccos(np.clip(np.asarray(R, float)[2, 2], -1.0, 1.0))))


def centre_of(name: str, position: ArrayLike, R: ArrayLike) -> FloatArray:
    """The geometric centre of an object whose frame origin is its bottom centre."""
    h = catalogue.get(name).size[2]
    return np.asarray(position, float) + np.asarray(R, float) @ np.array([0.0, 0.0, h / 2])


@dataclass(frozen=True)
class Predicate:
    """One condition of a judge set, as a task file states it."""

    kind: str
    params: Mapping[str, Any]
    label: str = ""

    def objects(self) -> list[str]:
        """The object names this predicate refers to (checked against the task's objects)."""
        keys = ("object", "support", "over", "target", "container", "in", "other")
        return [str(self.params[k]) for k in keys if k in self.params]

    def p(self, key: str) -> Any:
        return self.params[key]


@dataclass
class Tracker:
    """Largest lift and tilt of the watched objects during a run, and tilt while over a container.

    Fed by the caller each control cycle (:meth:`observe`) or each poll (:meth:`observe_pose`).
    """

    #: the predicate kinds that need a tracker
    KINDS: ClassVar[tuple[str, ...]] = ("lifted", "tilted", "tilted_over")

    start: Mapping[str, FloatArray]
    watched: tuple[str, ...] = ()
    #: (object, container, radius) whose tilt counts only over the container's start position
    over: tuple[tuple[str, str, float], ...] = ()
    max_z: dict[str, float] = field(default_factory=dict)
    max_tilt: dict[str, float] = field(default_factory=dict)
    max_tilt_over: dict[tuple[str, str, float], float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = set(self.watched) | {o for o, _c, _r in self.over}
        self.watched = tuple(sorted(names))
        for n in self.watched:
            self.max_z.setdefault(n, float(np.asarray(self.start[n], float)[2]))
            self.max_tilt.setdefault(n, 0.0)
        self._over_xy = {k: np.asarray(self.start[k[1]], float)[:2] for k in self.over}
        for k in self.over:
            self.max_tilt_over.setdefault(k, 0.0)

    @classmethod
    def for_predicates(
        cls, predicates: Iterable[Predicate], start: Mapping[str, ArrayLike], extra: Sequence[str] = ()
    ) -> Tracker:
        """A tracker of what ``predicates`` need (plus ``extra`` objects' lift and tilt)."""
        watched = set(extra)
        over: list[tuple[str, str, float]] = []
        for p in predicates:
            if p.kind in ("lifted", "tilted"):
                watched.add(str(p.p("object")))
            elif p.kind == "tilted_over":
                over.append((str(p.p("object")), str(p.p("over")), float(p.params.get("radius", 0.12))))
        start_f = {k: np.asarray(v, float) for k, v in start.items()}
        return cls(start_f, tuple(watched), tuple(dict.fromkeys(over)))

    def observe(self, name: str, position: ArrayLike, R: ArrayLike, centre: ArrayLike | None = None) -> None:
        """One observation of ``name``: frame origin, rotation matrix and (where the simulator
        knows it) its centre of mass; without it the geometric centre counts."""
        # plain floats and math: this runs every control cycle (500 Hz) while a run is watched
        z = float(position[2])  # type: ignore[index,arg-type]
        if z > self.max_z.get(name, -math.inf):
            self.max_z[name] = z
        t = math.degrees(math.acos(min(1.0, max(-1.0, float(R[2][2])))))  # type: ignore[index,arg-type]
        if t > self.max_tilt.get(name, 0.0):
            self.max_tilt[name] = t
        for key in self.over:
            if key[0] != name or t <= self.max_tilt_over[key]:
                continue
            c = np.asarray(centre, float) if centre is not None else centre_of(name, position, R)
            ox, oy = self._over_xy[key]
            if math.hypot(float(c[0]) - ox, float(c[1]) - oy) < key[2]:
                self.max_tilt_over[key] = t

    def observe_pose(self, name: str, pose: ArrayLike) -> None:
        p = np.asarray(pose, float)
        self.observe(name, p[:3], quat_to_matrix(p[3:]))


@dataclass
class Verdict:
    ok: bool
    detail: str
    checks: list[tuple[str, bool, str]] = field(default_factory=list)  # (kind, ok, text)


@dataclass
class _Ctx:
    final: Mapping[str, FloatArray]
    start: Mapping[str, FloatArray]
    tracker: Tracker | None
    contacts: Mapping[tuple[str, str], int]
    facts: Mapping[str, float]

    def pose(self, name: str) -> FloatArray:
        if name not in self.final:
            raise ValueError(f"the judge needs the pose of {name!r} after the run")
        return np.asarray(self.final[name], float)

    def start_pose(self, name: str) -> FloatArray:
        if name not in self.start:
            raise ValueError(f"the judge needs the pose of {name!r} at the start")
        return np.asarray(self.start[name], float)


def _mm(x: float) -> float:
    return x * 1000.0


def _lifted(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    o = p.p("object")
    if c.tracker is None or o not in c.tracker.max_z:
        raise ValueError(f"lifted {o}: the run was not tracked")
    lifted = c.tracker.max_z[o] - c.start_pose(o)[2]
    return lifted > float(p.p("min")), f"{p.label or 'lifted'} {_mm(lifted):.0f} mm"


def _resting_on(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    a, b = c.pose(p.p("object")), c.pose(p.p("support"))
    dz = float(a[2] - (b[2] + catalogue.get(p.p("support")).size[2]))
    dxy = float(np.hypot(*(a[:2] - b[:2])))
    ok = abs(dz) < float(p.p("max_dz")) and dxy < float(p.p("max_dxy"))
    return ok, f"on the {p.label or p.p('support')}: dz {_mm(dz):.1f} mm, dxy {_mm(dxy):.1f} mm"


def _upright(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    t = tilt_deg(quat_to_matrix(c.pose(p.p("object"))[3:]))
    return t < float(p.p("max_deg")), f"{p.label or 'upright'} (tilt {t:.1f}°)"


def _tilted(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    o = p.p("object")
    if c.tracker is None or o not in c.tracker.max_tilt:
        raise ValueError(f"tilted {o}: the run was not tracked")
    t = c.tracker.max_tilt[o]
    return t > float(p.p("min_deg")), f"{p.label or 'tilted'} at {t:.0f}°"


def _tilted_over(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    key = (str(p.p("object")), str(p.p("over")), float(p.params.get("radius", 0.12)))
    if c.tracker is None or key not in c.tracker.max_tilt_over:
        raise ValueError(f"tilted_over {key[0]} over {key[1]}: the run was not tracked")
    t = c.tracker.max_tilt_over[key]
    return t > float(p.p("min_deg")), f"max tilt over the {p.label or key[1]} {t:.0f}°"


def _not_moved(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    o = p.p("object")
    d = float(np.linalg.norm(c.pose(o)[:2] - c.start_pose(o)[:2]))
    return d < float(p.p("max")), f"{p.label or o} moved {_mm(d):.0f} mm"


def _above(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    o = p.p("object")
    z = float(c.pose(o)[2])
    return z > float(p.p("min_z")), f"{p.label or o} at z {_mm(z):.0f} mm"


def _over(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    o, t = p.p("object"), p.p("target")
    a = c.pose(o)
    centre = centre_of(o, a[:3], quat_to_matrix(a[3:]))
    d = float(np.hypot(*(centre[:2] - c.pose(t)[:2])))
    return d < float(p.p("max_dxy")), f"{p.label or o} {_mm(d):.0f} mm from the {t}'s axis"


def _inside(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    o, k = p.p("object"), p.p("container")
    a, b = c.pose(o), c.pose(k)
    centre = centre_of(o, a[:3], quat_to_matrix(a[3:]))
    sx, sy, h = catalogue.get(k).size
    r = 0.5 * min(sx, sy) - float(p.params.get("margin", 0.0))
    d = float(np.hypot(*(centre[:2] - b[:2])))
    dz = float(centre[2] - b[2])
    ok = d < r and 0.0 < dz < h
    return ok, f"{p.label or o} in the {k}: {_mm(d):.0f} mm from its axis, {_mm(dz):.0f} mm above its base"


def _seated_in(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    o, u = p.p("object"), p.p("in")
    a, b = c.pose(o), c.pose(u)
    R_u, R_o = quat_to_matrix(b[3:]), quat_to_matrix(a[3:])
    seat = b[:3] + R_u @ np.asarray(p.p("seat"), float)
    point = a[:3] + R_o @ np.asarray(p.params.get("point", (0.0, 0.0, 0.0)), float)
    off = float(np.linalg.norm(point - seat))
    axis = R_u[:, "xyz".index(str(p.params.get("axis", "x")))]
    ang = float(np.degrees(np.arccos(np.clip(abs(R_o[:, 2] @ axis), -1.0, 1.0))))
    ok = off < float(p.p("max_offset")) and ang < float(p.p("max_axis_deg"))
    of = p.params.get("of", u)
    return ok, f"{p.label or o} centre {_mm(off):.1f} mm from the seat, axis {ang:.0f}° off the {of}'s"


def _touching(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    key = (str(p.p("object")), str(p.p("other")))
    if key not in c.contacts:
        raise ValueError(f"touching {key[0]} / {key[1]}: the caller measured no contacts for it")
    ok = c.contacts[key] >= int(p.params.get("min", 1))
    return ok, f"{p.label or key[0] + ' touching ' + key[1]}: {ok}"


def _fact(p: Predicate, c: _Ctx) -> tuple[bool, str]:
    name = str(p.p("name"))
    if name not in c.facts:
        raise ValueError(f"fact {name!r} was not measured (measured: {sorted(c.facts)})")
    v = float(c.facts[name])
    ok = True
    if "min" in p.params:
        ok = ok and v > float(p.params["min"])
    if "max" in p.params:
        ok = ok and v < float(p.params["max"])
    scale, unit = float(p.params.get("scale", 1000.0)), str(p.params.get("unit", "mm"))
    return ok, f"{p.label or name} {v * scale:.2f} {unit}".rstrip()


_Eval = Callable[[Predicate, _Ctx], tuple[bool, str]]
#: kind -> (required parameters, optional parameters, evaluator)
PREDICATES: dict[str, tuple[tuple[str, ...], tuple[str, ...], _Eval]] = {
    "lifted": (("object", "min"), (), _lifted),
    "resting_on": (("object", "support", "max_dz", "max_dxy"), (), _resting_on),
    "upright": (("object", "max_deg"), (), _upright),
    "tilted": (("object", "min_deg"), (), _tilted),
    "tilted_over": (("object", "over", "min_deg"), ("radius",), _tilted_over),
    "not_moved": (("object", "max"), (), _not_moved),
    "above": (("object", "min_z"), (), _above),
    "over": (("object", "target", "max_dxy"), (), _over),
    "inside": (("object", "container"), ("margin",), _inside),
    "seated_in": (
        ("object", "in", "seat", "max_offset", "max_axis_deg"),
        ("point", "axis", "of"),
        _seated_in,
    ),
    "touching": (("object", "other"), ("min",), _touching),
    "fact": (("name",), ("min", "max", "scale", "unit"), _fact),
}


def parse_predicate(raw: Mapping[str, Any]) -> Predicate:
    """``{kind: {param: value, ..., label: ...}}`` -> :class:`Predicate`; ValueError says what is wrong."""
    if not isinstance(raw, Mapping) or len(raw) != 1:
        raise ValueError(f"a predicate is one mapping {{kind: {{...}}}}, got {raw!r}")
    ((kind, params),) = raw.items()
    if kind not in PREDICATES:
        raise ValueError(f"unknown predicate {kind!r}; known: {', '.join(PREDICATES)}")
    if not isinstance(params, Mapping):
        raise ValueError(f"{kind}: parameters are a mapping, got {params!r}")
    required, optional, _ = PREDICATES[kind]
    params = dict(params)
    label = str(params.pop("label", ""))
    missing = [k for k in required if k not in params]
    unknown = [k for k in params if k not in required and k not in optional]
    if missing:
        raise ValueError(f"{kind}: missing {missing}")
    if unknown:
        raise ValueError(f"{kind}: unknown parameter(s) {unknown}; it takes {list(required + optional)}")
    for k, v in params.items():
        if k in ("seat", "point"):
            if not (isinstance(v, (list, tuple)) and len(v) == 3):
                raise ValueError(f"{kind}.{k}: three numbers (m), got {v!r}")
            params[k] = tuple(float(x) for x in v)
        elif k in (
            "object",
            "support",
            "over",
            "target",
            "container",
            "in",
            "other",
            "name",
            "unit",
            "of",
            "axis",
        ):
            params[k] = str(v)
        elif not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ValueError(f"{kind}.{k}: a number, got {v!r}")
    if kind == "seated_in" and params.get("axis", "x") not in ("x", "y", "z"):
        raise ValueError(f"seated_in.axis: x, y or z, got {params['axis']!r}")
    return Predicate(kind, params, label)


def judge(
    predicates: Sequence[Predicate],
    final: Mapping[str, ArrayLike],
    start: Mapping[str, ArrayLike],
    tracker: Tracker | None = None,
    contacts: Mapping[tuple[str, str], int] | None = None,
    facts: Mapping[str, float] | None = None,
) -> Verdict:
    """Judge ``predicates`` (all must hold) over the true poses ``final`` after the run."""
    ctx = _Ctx(
        {k: np.asarray(v, float) for k, v in final.items()},
        {k: np.asarray(v, float) for k, v in start.items()},
        tracker,
        contacts or {},
        facts or {},
    )
    checks = []
    for p in predicates:
        ok, text = PREDICATES[p.kind][2](p, ctx)
        checks.append((p.kind, bool(ok), text))
    return Verdict(all(ok for _k, ok, _t in checks), ", ".join(t for _k, _o, t in checks), checks)


def contact_pairs(predicates: Iterable[Predicate]) -> list[tuple[str, str]]:
    """The (object, other) pairs whose contacts the caller must measure for ``touching``."""
    return list(
        dict.fromkeys((str(p.p("object")), str(p.p("other"))) for p in predicates if p.kind == "touching")
    )


__all__ = [
    "PREDICATES",
    "Predicate",
    "Tracker",
    "Verdict",
    "centre_of",
    "contact_pairs",
    "judge",
    "parse_predicate",
    "tilt_deg",
]
