"""Compatibility of frames taken from skills (beyond the thesis, its future work 8.5), measured
from the frames' own predicted variances: a frame *owns* a time step when its variance is lower
than every other frame's by a factor of at least ``ratio`` (and by more than ``tau``) in every
pose output, and two frames *conflict* where both are confident and neither dominates.
Gripper opening is reported but not used: it is the same data in every frame, so frames of
one skill are always equally sure of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .combine import POSE_DIMS, region_bounds
from .errors import SkillError
from .frames import GRIPPER, OUTPUT_LABELS
from .tpkmp import FrameModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


Verdict = Literal["compatible", "needs_manipulation", "incompatible"]


@dataclass
class FrameCompat:
    label: str
    critical_s: float  # centre of the frame's critical (most confident) motion, normalised time
    critical_interval: tuple[float, float]
    region: int  # index of the equal region (of P) the critical centre falls in
    owned_fraction: float
    owned_intervals: list[tuple[float, float]]


@dataclass
class PairCompat:
    first: str
    second: str
    status: Verdict
    reason: str


@dataclass
class CompatibilityReport:
    """What :func:`analyze_compatibility` found; ``to_dict()`` is what the CLI and the bus return."""

    verdict: Verdict
    reasons: list[str]
    frames: list[FrameCompat]
    pairs: list[PairCompat]
    owner: list[int]  # per reference point: owning frame index, -1 where none dominates
    unowned_fraction: float
    conflict_fraction: float
    conflict_intervals: list[tuple[float, float]]
    gripper_note: str
    params: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["owner"] = [int(x) for x in self.owner]
        return d


def _intervals(mask: NDArray[np.bool_], s: FloatArray) -> list[tuple[float, float]]:
    out = []
    n = len(mask)
    i = 0
    while i < n:
        if mask[i]:
            j = i
            while j + 1 < n and mask[j + 1]:
                j += 1
            out.append((float(s[i]), float(s[j])))
            i = j + 1
        else:
            i += 1
    return out


def owners(var: FloatArray, ratio: float, tau: float) -> IntArray:
    """Owning frame per time step from variances (P, N, D): below all others by ``ratio`` and ``tau``."""
    P, N, _ = var.shape
    own = np.full(N, -1, dtype=np.int64)
    if P == 1:
        own[:] = 0
        return own
    for p in range(P):
        others = [q for q in range(P) if q != p]
        ok = np.ones(N, dtype=bool)
        for q in others:
            ok &= np.all(var[q] >= ratio * var[p], axis=1) & np.all(var[q] - var[p] > tau, axis=1)
        own[ok] = p
    return own


def _ordered_runs(own: IntArray, frames: Sequence[int]) -> bool:
    """Owned steps (ignoring unowned) read frames[0]…, frames[1]… in order, each present."""
    seq = [int(x) for x in own if x >= 0]
    runs: list[int] = []
    for x in seq:
        if not runs or runs[-1] != x:
            runs.append(x)
    return runs == list(frames)


def critical_motion(var: FloatArray, s: FloatArray, level: float = 0.25) -> tuple[float, tuple[float, float]]:
    """Centre and extent of a frame's most confident stretch from its pose variances (N, D).

    The confidence profile is the mean log-variance over the pose outputs; the critical
    stretch is the contiguous run around its minimum that stays below
    ``min + level · (max − min)``.
    """
    c = np.mean(np.log(np.maximum(var, 1e-300)), axis=1)
    lo, hi = float(np.min(c)), float(np.max(c))
    thr = lo + level * (hi - lo)
    i0 = int(np.argmin(c))
    a = i0
    while a > 0 and c[a - 1] <= thr:
        a -= 1
    b = i0
    while b + 1 < len(c) and c[b + 1] <= thr:
        b += 1
    return float(0.5 * (s[a] + s[b])), (float(s[a]), float(s[b]))


def confident_mask(var: FloatArray, level: float = 0.5, flat_ratio: float = 10.0) -> NDArray[np.bool_]:
    """Where a frame is confident, per time step and output (P, N, D), relative to its own range.

    A frame is confident in output ``o`` at ``n`` when its log-variance there lies in the
    lower ``level`` of its range over time; an output whose variance never changes by more
    than ``flat_ratio`` is consistently demonstrated, hence confident throughout.
    """
    logv = np.log(np.maximum(var, 1e-300))
    lo = logv.min(axis=1, keepdims=True)
    hi = logv.max(axis=1, keepdims=True)
    flat = (hi - lo) < np.log(flat_ratio)
    return (logv <= lo + level * (hi - lo)) | flat


def conflicts(var: FloatArray, conf: NDArray[np.bool_], ratio: float) -> NDArray[np.bool_]:
    """(N, D): two frames both confident in an output and neither below the other by ``ratio``."""
    P, N, D = var.shape
    out = np.zeros((N, D), dtype=bool)
    for p in range(P):
        for q in range(p + 1, P):
            r = np.maximum(var[p], var[q]) / np.maximum(np.minimum(var[p], var[q]), 1e-300)
            out |= conf[p] & conf[q] & (r < ratio)
    return out


def analyze_compatibility(
    frames: Sequence[FrameModel],
    labels: Sequence[str] | None = None,
    ratio: float = 10.0,
    tau: float = 0.0,
    max_conflict: float = 0.05,
    n_points: int | None = None,
) -> CompatibilityReport:
    """Which frames combine as they are, which need covariance manipulation, which cannot.

    From each frame's predicted variances (its own frame, pose outputs) on a common grid:

    - a frame *owns* a time step when it is below every other frame by ``ratio`` (and ``tau``)
      in every pose output;
    - a step is *in conflict* when two frames are both confident (low in their own range) in
      some output and neither dominates there: the fused prediction would blend them. Steps
      where no frame is confident are transitions, which the product of Gaussians
      interpolates harmlessly.

    Verdicts:
    - compatible: owned steps form P consecutive runs in frame order, conflicts cover at most
      ``max_conflict`` of the trajectory, and each frame's critical motion lies in its own run;
    - needs_manipulation: not compatible as is, but frame j's critical motion falls in the
      j-th of the P equal regions that manipulation uses, for every j;
    - incompatible: two frames have their critical motion in the same region, or a frame's
      critical motion lies in another frame's region (the order cannot work).
    """
    frames = list(frames)
    if not frames:
        raise SkillError("compatibility needs at least one frame")
    P = len(frames)
    labels = (
        list(labels) if labels is not None else [f.name or f"frame_{i + 1}" for i, f in enumerate(frames)]
    )
    if len(labels) != P:
        raise SkillError(f"{len(labels)} labels for {P} frames")
    N = int(n_points or max(f.kmp.n_points_ for f in frames))
    s = np.linspace(0.0, 1.0, N)
    var_all = np.stack([np.einsum("nii->ni", f.kmp.predict(s)[1]) for f in frames])  # type: ignore[arg-type]
    var = var_all[:, :, list(POSE_DIMS)]
    conf = confident_mask(var)

    own = owners(var, ratio, tau)
    clash = conflicts(var, conf, ratio)  # (N, 9)
    clash_any = np.asarray(clash.any(axis=1), dtype=bool)
    regions = region_bounds(N, P)

    def index_of(x: float) -> int:
        return min(int(round(x * (N - 1))), N - 1)

    def region_of(x: float) -> int:
        idx = index_of(x)
        return next(j for j, (lo, hi) in enumerate(regions) if lo <= idx < hi)

    fr: list[FrameCompat] = []
    for p in range(P):
        centre, interval = critical_motion(var[p], s)
        mask = own == p
        fr.append(
            FrameCompat(
                label=labels[p],
                critical_s=centre,
                critical_interval=interval,
                region=region_of(centre),
                owned_fraction=float(np.mean(mask)),
                owned_intervals=_intervals(mask, s),
            )
        )

    unowned = float(np.mean(own < 0))
    conflict_fraction = float(np.mean(clash_any)) if P > 1 else 0.0
    reasons: list[str] = []
    ordered = _ordered_runs(own, range(P))
    crit_ok = all(own[index_of(fr[p].critical_s)] == p for p in range(P))
    as_is = ordered and conflict_fraction <= max_conflict and crit_ok
    same_region = [(p, q) for p in range(P) for q in range(p + 1, P) if fr[p].region == fr[q].region]
    misplaced = [p for p in range(P) if fr[p].region != p]

    if P == 1:
        verdict: Verdict = "compatible"
        reasons.append("a single frame needs no arbitration")
    elif as_is:
        verdict = "compatible"
        reasons.append(
            "each frame owns one consecutive region in frame order, its critical motion lies in it, "
            f"and no two frames are confident at the same time (conflicts {conflict_fraction:.0%})"
        )
    else:
        if not ordered:
            reasons.append(
                "the frames' dominant regions do not form consecutive runs in frame order as they are"
            )
        if conflict_fraction > max_conflict:
            dims = [OUTPUT_LABELS[d] for d in np.flatnonzero(clash.any(axis=0))]
            reasons.append(
                f"two frames are equally confident over {conflict_fraction:.0%} of the trajectory "
                f"(in {', '.join(dims)}; limit {max_conflict:.0%}): their predictions would blend there"
            )
        if not crit_ok and ordered:
            reasons.append("a frame's critical motion lies outside the region it dominates")
        if same_region or misplaced:
            verdict = "incompatible"
            for p, q in same_region:
                reasons.append(
                    f"{labels[p]} and {labels[q]} both have their critical motion in region "
                    f"{fr[p].region + 1} of {P} (s≈{fr[p].critical_s:.2f} and s≈{fr[q].critical_s:.2f}); "
                    "manipulation cannot give both their own region"
                )
            for p in misplaced:
                if not any(p in pair for pair in same_region):
                    reasons.append(
                        f"{labels[p]} has its critical motion at s≈{fr[p].critical_s:.2f}, in region "
                        f"{fr[p].region + 1}, but is frame {p + 1} of {P}: reorder the frames"
                    )
        else:
            verdict = "needs_manipulation"
            reasons.append(
                "each frame's critical motion lies in its own region: covariance manipulation can make "
                "them compatible"
            )

    pairs: list[PairCompat] = []
    for p in range(P):
        for q in range(p + 1, P):
            sub_var = var[[p, q]]
            sub = owners(sub_var, ratio, tau)
            sub_clash = conflicts(sub_var, conf[[p, q]], ratio)
            sub_cf = float(np.mean(sub_clash.any(axis=1)))
            ok_crit = sub[index_of(fr[p].critical_s)] == 0 and sub[index_of(fr[q].critical_s)] == 1
            if _ordered_runs(sub, [0, 1]) and sub_cf <= max_conflict and ok_crit:
                pairs.append(
                    PairCompat(
                        labels[p],
                        labels[q],
                        "compatible",
                        f"{labels[p]} dominates first, {labels[q]} after; conflicts {sub_cf:.0%}",
                    )
                )
            elif fr[p].region == fr[q].region:
                pairs.append(
                    PairCompat(
                        labels[p],
                        labels[q],
                        "incompatible",
                        f"both critical in region {fr[p].region + 1} (s≈{fr[p].critical_s:.2f}, "
                        f"s≈{fr[q].critical_s:.2f})",
                    )
                )
            elif fr[p].critical_s < fr[q].critical_s:
                dims = [OUTPUT_LABELS[d] for d in np.flatnonzero(sub_clash.any(axis=0))]
                pairs.append(
                    PairCompat(
                        labels[p],
                        labels[q],
                        "needs_manipulation",
                        f"both confident at once over {sub_cf:.0%} of the trajectory"
                        + (f" (in {', '.join(dims)})" if dims else ""),
                    )
                )
            else:
                pairs.append(
                    PairCompat(
                        labels[p],
                        labels[q],
                        "incompatible",
                        f"{labels[q]}'s critical motion (s≈{fr[q].critical_s:.2f}) comes before "
                        f"{labels[p]}'s (s≈{fr[p].critical_s:.2f})",
                    )
                )

    g = var_all[:, :, GRIPPER]
    g_ratio = float(np.max(g) / max(float(np.min(g)), 1e-300)) if P > 1 else 1.0
    note = (
        "gripper opening is not frame-dependent, so it is not used for ownership; "
        f"its predicted variances span a factor {g_ratio:.3g} across frames and time"
    )
    return CompatibilityReport(
        verdict=verdict,
        reasons=reasons,
        frames=fr,
        pairs=pairs,
        owner=own.tolist(),
        unowned_fraction=unowned,
        conflict_fraction=conflict_fraction,
        conflict_intervals=_intervals(clash_any, s) if P > 1 else [],
        gripper_note=note,
        params={"ratio": ratio, "tau": tau, "max_conflict": max_conflict, "n_points": N},
    )
