"""Physical plausibility of what reaches the skill engine from outside: frames, durations, demonstrations.

Why here and not only in the robot's safety checks: a NaN or a pose at 1e300 turns every
number of a prediction into NaN, and NaN compares false with every limit, so a reference built
from it slipped through the robot's table, workspace, reach and speed checks (issue 11, 3).
A demonstration recorded 1 m below the table was trained into a skill (issue 11, 7). So the
engine refuses such input at its door, with a reason a person can act on, before any maths.

The limits are deliberately loose: they catch numbers that cannot describe this cell (a table
top at ``z = 0`` in the robot base frame, an arm of about 0.8 m reach), not poses the robot
might merely find hard. Tighter, arm-specific limits stay with the robot's safety checks.

Quaternions: a frame or demonstration quaternion whose norm is within
:data:`QUAT_NORM_TOLERANCE` of 1 is accepted and normalised before use (rounding in JSON or
float32 sensors); anything further from unit length is refused, since it is not a rotation and
normalising it would silently guess what was meant.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DemonstrationError, FrameError, SkillError

FloatArray = NDArray[np.float64]

#: Table top height in the robot base frame (``services.sim.world.TABLE_Z``; not imported so
#: the skills service does not load the simulator; a test checks they agree).
TABLE_Z = 0.0
#: A frame (an object on or near the table) farther than this from the robot base is no object of
#: this cell: the arm reaches about 0.8 m, the camera sees about 2 m.
MAX_FRAME_DISTANCE_M = 5.0
#: An object frame this far below the table top is not on the table (nor on the floor beside it).
MIN_FRAME_Z_M = TABLE_Z - 0.5
#: |‖q‖ − 1| accepted (and normalised); beyond it a quaternion is refused.
QUAT_NORM_TOLERANCE = 1e-3
#: Longest prediction asked for: demonstrations last 5–20 s; five minutes is far slower than any.
MAX_DURATION_S = 300.0
#: The end-effector of a recorded demonstration: never more than this below the (rigid) table top
#: (the pads touch it at about +12 mm; 2 cm covers sensor noise and compliance).
MIN_DEMO_Z_M = TABLE_Z - 0.02
#: Nor farther than this from the robot base (reach about 0.8 m from a shoulder 0.34 m up).
MAX_DEMO_DISTANCE_M = 1.5
#: Nor faster than this between samples (a person guiding the arm; the iiwa's tool tops ~2 m/s).
MAX_DEMO_SPEED_M_S = 5.0
#: A demonstration longer than this is not one demonstration.
MAX_DEMO_DURATION_S = 600.0


def _quat_problem(q: FloatArray) -> tuple[int, float] | None:
    """(row, norm) of the first quaternion off unit length by more than the tolerance."""
    n = np.linalg.norm(q, axis=-1)
    bad = np.abs(n - 1.0) > QUAT_NORM_TOLERANCE
    if np.any(bad):
        i = int(np.argmax(bad))
        return i, float(n[i])
    return None


def check_frames(frames: ArrayLike, what: str = "frames", names: Sequence[str] | None = None) -> FloatArray:
    """Frame poses (P, 7), finite, within reach of this cell, unit quaternions (normalised).

    Raises :class:`FrameError` naming the frame and the number that is wrong.
    """
    try:
        arr = np.array(frames, dtype=np.float64)
    except (TypeError, ValueError, OverflowError, RecursionError) as exc:
        raise FrameError(f"{what}: frame poses must be numbers ({type(exc).__name__})") from None
    if arr.ndim == 1 and arr.shape == (7,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 7:
        raise FrameError(
            f"{what}: each frame pose must be 7 numbers [x, y, z, qx, qy, qz, qw], got {arr.shape}"
        )

    def label(i: int) -> str:
        return f"frame {i}" + (f" ({names[i]})" if names is not None and i < len(names) else "")

    bad = ~np.isfinite(arr)
    if np.any(bad):
        i, j = (int(v) for v in np.argwhere(bad)[0])
        raise FrameError(f"{what}: {label(i)} has a NaN or infinite value (component {j}: {arr[i, j]})")
    with np.errstate(over="ignore"):  # 1e300 squared is inf: still "too far", without a warning
        dist = np.linalg.norm(arr[:, :3], axis=1)
    far = dist > MAX_FRAME_DISTANCE_M
    if np.any(far):
        i = int(np.argmax(far))
        raise FrameError(
            f"{what}: {label(i)} is {dist[i]:.3g} m from the robot base; frames farther than "
            f"{MAX_FRAME_DISTANCE_M:g} m are not objects of this cell"
        )
    low = arr[:, 2] < MIN_FRAME_Z_M
    if np.any(low):
        i = int(np.argmax(low))
        raise FrameError(
            f"{what}: {label(i)} is at z = {arr[i, 2]:.3g} m, more than {TABLE_Z - MIN_FRAME_Z_M:g} m "
            "below the table top"
        )
    q = _quat_problem(arr[:, 3:7])
    if q is not None:
        raise FrameError(
            f"{what}: {label(q[0])} has a quaternion of norm {q[1]:.6g}; a rotation needs norm 1 "
            f"(within {QUAT_NORM_TOLERANCE:g}; near-unit ones are normalised)"
        )
    arr[:, 3:7] /= np.linalg.norm(arr[:, 3:7], axis=1, keepdims=True)
    return arr


def check_duration(duration: float | None) -> float | None:
    """``None`` (the skill's own) or a duration in (0, :data:`MAX_DURATION_S`] seconds."""
    if duration is None:
        return None
    try:
        d = float(duration)
    except (TypeError, ValueError, OverflowError):
        raise SkillError(f"duration must be a number of seconds, got {duration!r}") from None
    if not np.isfinite(d) or d <= 0.0:
        raise SkillError(f"duration must be a positive, finite number of seconds, got {duration!r}")
    if d > MAX_DURATION_S:
        raise SkillError(
            f"duration {d:.6g} s is longer than the {MAX_DURATION_S:g} s a prediction may span "
            "(demonstrations last seconds; ask for a slower execution within that)"
        )
    return d


def demonstration_problem(
    t: ArrayLike, pose: ArrayLike, frames: ArrayLike, gripper: ArrayLike | None = None
) -> str | None:
    """Why a recorded demonstration cannot have happened in this cell, or ``None`` when it could.

    Checked: finite numbers, time non-decreasing (a repeated timestamp is merged when the
    demonstration is created) over at most :data:`MAX_DEMO_DURATION_S`, the end-effector
    above the table (:data:`MIN_DEMO_Z_M`), within :data:`MAX_DEMO_DISTANCE_M` of the base,
    no faster than :data:`MAX_DEMO_SPEED_M_S`, unit quaternions, gripper in [0, 1], and
    plausible object frames (:func:`check_frames`).
    """
    try:
        t_arr = np.asarray(t, dtype=np.float64)
        p_arr = np.asarray(pose, dtype=np.float64)
        g_arr = None if gripper is None else np.asarray(gripper, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        return "not numeric arrays"
    if t_arr.ndim != 1 or len(t_arr) < 2 or p_arr.shape != (len(t_arr), 7):
        return f"times {t_arr.shape} and poses {p_arr.shape} do not match"
    for name, arr in (("t", t_arr), ("pose", p_arr), ("gripper", g_arr)):
        if arr is not None and not np.all(np.isfinite(arr)):
            return f"'{name}' contains NaN or infinite values"
    dt = np.diff(t_arr)
    if np.any(dt < 0):  # repeated timestamps are merged when the demonstration is created
        return f"time goes back at sample {int(np.argmax(dt < 0)) + 1}"
    if not dt.any():
        return "every sample has the same time"
    if not np.all(dt > 0):  # judge the samples training keeps (the first of each repeat)
        keep = np.concatenate([[True], dt > 0])
        t_arr, p_arr = t_arr[keep], p_arr[keep]
        g_arr = None if g_arr is None else g_arr[keep]
        dt = np.diff(t_arr)
    span = float(t_arr[-1] - t_arr[0])
    if span > MAX_DEMO_DURATION_S:
        return f"it lasts {span:.6g} s (a demonstration lasts at most {MAX_DEMO_DURATION_S:g} s)"
    z = p_arr[:, 2]
    if np.any(z < MIN_DEMO_Z_M):
        i = int(np.argmin(z))
        return (
            f"the end-effector goes to z = {z[i]:.3f} m at t = {t_arr[i] - t_arr[0]:.2f} s, "
            f"below the table top ({TABLE_Z:g} m, {TABLE_Z - MIN_DEMO_Z_M:g} m tolerance)"
        )
    with np.errstate(over="ignore"):
        dist = np.linalg.norm(p_arr[:, :3], axis=1)
    if np.any(dist > MAX_DEMO_DISTANCE_M):
        i = int(np.argmax(dist))
        return (
            f"the end-effector is {dist[i]:.3g} m from the robot base "
            f"(the arm reaches < {MAX_DEMO_DISTANCE_M:g} m)"
        )
    with np.errstate(over="ignore"):
        speed = np.linalg.norm(np.diff(p_arr[:, :3], axis=0), axis=1) / dt
    if np.any(speed > MAX_DEMO_SPEED_M_S):
        i = int(np.argmax(speed))
        return (
            f"the end-effector moves at {speed[i]:.3g} m/s at t = {t_arr[i] - t_arr[0]:.2f} s "
            f"(a guided arm moves < {MAX_DEMO_SPEED_M_S:g} m/s)"
        )
    q = _quat_problem(p_arr[:, 3:7])
    if q is not None:
        return f"the end-effector quaternion at sample {q[0]} has norm {q[1]:.6g}, not 1"
    if g_arr is not None and (np.any(g_arr < -0.05) or np.any(g_arr > 1.05)):
        return f"the gripper opening leaves [0, 1] ({float(g_arr.min()):.3g}..{float(g_arr.max()):.3g})"
    try:
        check_frames(frames, what="its object frames")
    except FrameError as exc:
        return str(exc)
    return None


def check_demonstration(
    t: ArrayLike,
    pose: ArrayLike,
    frames: ArrayLike,
    gripper: ArrayLike | None = None,
    label: str = "demonstration",
) -> None:
    """Raise :class:`DemonstrationError` with :func:`demonstration_problem`'s reason, if any."""
    why = demonstration_problem(t, pose, frames, gripper)
    if why is not None:
        raise DemonstrationError(f"{label} is not physically possible: {why}")
