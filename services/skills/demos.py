"""Reading demonstrations and frame poses from files (DEMOS.json, FRAMES.json, MCAP recordings).

DEMOS.json::

    {"demos": [{"t": [s...], "pose": [[x, y, z, qx, qy, qz, qw], ...],
                "gripper": [0..1, ...],            # optional, 0 closed .. 1 open (default 1)
                "frames": [{"name": "cracker_box", "pose": [x, y, z, qx, qy, qz, qw]}, ...],
                "episode_id": "...", "task": "..."}]}   # optional

FRAMES.json: ``{"frames": [{"name": ..., "pose": [...]}, ...]}`` in object order.
Every problem raises :class:`DemonstrationError` / :class:`FrameError` naming the file,
the demonstration and the field.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import DemonstrationError, FrameError
from .tpkmp import Demonstration, check_frame_poses

DEMO_KEYS = {"t", "pose", "gripper", "frames", "episode_id", "task"}


def _read_json(path: str | Path, err: type[Exception]) -> Any:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise err(f"cannot read {p}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise err(f"{p} is not UTF-8 text (byte {exc.start})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise err(f"{p} is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    except RecursionError:  # thousands of nested brackets: the parser recurses per level
        raise err(f"{p} is nested too deeply to be demonstrations or frames") from None


def _frames_from(items: Any, where: str, err: type[Exception]) -> tuple[list[str], list[Any]]:
    if not isinstance(items, list) or not items:
        raise err(f"{where}: 'frames' must be a non-empty list of {{name, pose}} objects")
    names, poses = [], []
    for j, fr in enumerate(items):
        if not isinstance(fr, dict) or "pose" not in fr:
            raise err(f"{where}: frame {j} must be an object with 'name' and 'pose'")
        extra = set(fr) - {"name", "pose"}
        if extra:
            raise err(f"{where}: frame {j} has unknown key(s) {', '.join(sorted(extra))}")
        names.append(str(fr.get("name", f"frame_{j + 1}")))
        poses.append(fr["pose"])
    return names, poses


def demos_from_data(data: Any, source: str = "demonstrations") -> list[Demonstration]:
    """Demonstrations from the parsed DEMOS.json document."""
    if not isinstance(data, dict) or "demos" not in data:
        raise DemonstrationError(f"{source}: expected an object with a 'demos' list")
    extra = set(data) - {"demos"}
    if extra:
        raise DemonstrationError(f"{source}: unknown top-level key(s) {', '.join(sorted(extra))}")
    items = data["demos"]
    if not isinstance(items, list) or not items:
        raise DemonstrationError(f"{source}: 'demos' must be a non-empty list")
    out = []
    for i, d in enumerate(items):
        where = f"{source}: demonstration {i}"
        if not isinstance(d, dict):
            raise DemonstrationError(f"{where} must be an object")
        unknown = set(d) - DEMO_KEYS
        if unknown:
            raise DemonstrationError(
                f"{where} has unknown key(s) {', '.join(sorted(unknown))}; "
                f"allowed: {', '.join(sorted(DEMO_KEYS))}"
            )
        for key in ("t", "pose", "frames"):
            if key not in d:
                raise DemonstrationError(f"{where} lacks '{key}'")
        names, poses = _frames_from(d["frames"], where, DemonstrationError)
        out.append(
            _to_demo(
                d["t"], d["pose"], poses, d.get("gripper"), names, d.get("episode_id"), d.get("task"), where
            )
        )
    n0 = out[0].n_frames
    for i, dm in enumerate(out):
        if dm.n_frames != n0:
            raise DemonstrationError(
                f"{source}: demonstration {i} has {dm.n_frames} frame(s) but demonstration 0 has {n0}"
            )
    return out


def _to_demo(
    t: Any, pose: Any, frames: Any, gripper: Any, names: Sequence[str], episode_id: Any, task: Any, where: str
) -> Demonstration:
    def arr(x: Any, what: str) -> NDArray[np.float64]:
        try:
            return np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError, OverflowError, RecursionError):
            raise DemonstrationError(
                f"{where}: '{what}' must be numbers (a ragged or non-numeric list?)"
            ) from None

    return Demonstration.create(
        arr(t, "t"),
        arr(pose, "pose"),
        arr(frames, "frames"),
        None if gripper is None else arr(gripper, "gripper"),
        frame_names=names,
        episode_id=None if episode_id is None else str(episode_id),
        task=None if task is None else str(task),
        label=where,
    )


def load_demos_json(path: str | Path) -> list[Demonstration]:
    return demos_from_data(_read_json(path, DemonstrationError), source=str(path))


def demos_to_data(demos: Sequence[Demonstration]) -> dict[str, Any]:
    """The DEMOS.json document for demonstrations (inverse of :func:`demos_from_data`)."""
    return {
        "demos": [
            {
                "t": d.t.tolist(),
                "pose": d.pose.tolist(),
                "gripper": d.gripper.tolist(),
                "frames": [
                    {"name": n, "pose": p.tolist()} for n, p in zip(d.frame_names, d.frames, strict=True)
                ],
                **({"episode_id": d.episode_id} if d.episode_id else {}),
                **({"task": d.task} if d.task else {}),
            }
            for d in demos
        ]
    }


def load_frames_json(path: str | Path) -> tuple[list[str], NDArray[np.float64]]:
    """Names and poses (P, 7) from FRAMES.json."""
    data = _read_json(path, FrameError)
    if not isinstance(data, dict) or "frames" not in data:
        raise FrameError(f"{path}: expected an object with a 'frames' list")
    names, poses = _frames_from(data["frames"], str(path), FrameError)
    try:
        arr = np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError, OverflowError, RecursionError):
        raise FrameError(f"{path}: every frame pose must be 7 numbers") from None
    return names, check_frame_poses(arr, what=str(path))
