"""Synthetic demonstrations with a known answer, for tests, benchmarks and examples.

These are not a stand-in for recorded demonstrations (those come from the simulated arm
through the recorder); they are scripted end-effector paths whose frame-relative key poses
are known exactly, so a test can check that a TP-KMP trained on them reproduces those poses
for objects it has never seen. Paths are minimum-jerk in position and slerp in
orientation between key poses, sampled at 100 Hz, with small per-demonstration noise
so the reference covariances are not degenerate.

Generators, named for the motion's shape (frame-relative key poses; the end-effector z axis is
the approach axis):

- ``place``: grasp object 1 from above, put it on object 2 (frames: object to grasp, object to
  place on). Objects vary in position, yaw and tilt (~25°).
- ``pour``: grasp object 1 from the side, pour over object 2. Objects vary in position only
  (upright, fixed yaw), so orientation is consistent in every frame — the situation of thesis
  Figure 5.5.
- ``insert``: one frame (a measurement unit); the first half holds an arbitrary pose, the
  second half approaches and inserts (thesis 5.2.3), so the first half has high variance.

Which task a generator stands in for is the task file's (``synthetic: place``, tasks/*.yaml):
:func:`make_skill_demos` takes a generator's name or a task's (:func:`generator_for`), and
``skillweave skills synth`` offers the registry's tasks that name one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from shared.geometry import matrix_to_pose, pose_to_matrix, rotation_about

from .tpkmp import Demonstration

if TYPE_CHECKING:
    from shared.tasks import TaskRegistry

FloatArray = NDArray[np.float64]

#: End-effector pointing down (its z axis along the frame's −z), x along the frame's x.
DOWN = rotation_about([1.0, 0.0, 0.0], np.pi)
#: End-effector approaching horizontally along the frame's +x (z axis → +x).
SIDE = rotation_about([0.0, 1.0, 0.0], np.pi / 2)
HOME = np.array([0.45, 0.0, 0.55])


def local_pose(offset: tuple[float, float, float], R: FloatArray) -> FloatArray:
    """4×4 pose of the end-effector relative to a frame."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = offset
    return T


# Frame-relative key poses (what generalisation tests check against).
GRASP_TOP = local_pose((0.0, 0.0, 0.02), DOWN)
PRE_GRASP_TOP = local_pose((0.0, 0.0, 0.14), DOWN)
PLACE_TOP = local_pose((0.0, 0.0, 0.10), DOWN)
PRE_PLACE_TOP = local_pose((0.0, 0.0, 0.22), DOWN)
GRASP_SIDE = local_pose((-0.03, 0.0, 0.05), SIDE)
PRE_GRASP_SIDE = local_pose((-0.15, 0.0, 0.05), SIDE)
POUR = local_pose((0.0, 0.0, 0.25), SIDE @ rotation_about([0.0, 0.0, 1.0], np.pi / 2))
INSERT = local_pose((0.0, 0.0, 0.06), DOWN)
PRE_INSERT = local_pose((0.0, 0.0, 0.20), DOWN)


@dataclass(frozen=True)
class Key:
    s: float  # normalised time at which the key pose is reached
    frame: int  # -1: base frame, else object frame index
    T: FloatArray  # pose in that frame
    gripper: float


GRASP_AND_PLACE_KEYS = (
    Key(0.00, -1, local_pose(tuple(HOME), DOWN), 1.0),
    Key(0.20, 0, PRE_GRASP_TOP, 1.0),
    Key(0.30, 0, GRASP_TOP, 1.0),
    Key(0.36, 0, GRASP_TOP, 0.0),
    Key(0.46, 0, PRE_GRASP_TOP, 0.0),
    Key(0.70, 1, PRE_PLACE_TOP, 0.0),
    Key(0.80, 1, PLACE_TOP, 0.0),
    Key(0.86, 1, PLACE_TOP, 1.0),
    Key(1.00, 1, PRE_PLACE_TOP, 1.0),
)
GRASP_AND_POUR_KEYS = (
    Key(0.00, -1, local_pose(tuple(HOME), DOWN), 1.0),
    Key(0.20, 0, PRE_GRASP_SIDE, 1.0),
    Key(0.30, 0, GRASP_SIDE, 1.0),
    Key(0.36, 0, GRASP_SIDE, 0.0),
    Key(0.46, 0, local_pose((-0.03, 0.0, 0.20), SIDE), 0.0),
    Key(0.70, 1, local_pose((0.0, 0.0, 0.25), SIDE), 0.0),
    Key(0.85, 1, POUR, 0.0),
    Key(1.00, 1, local_pose((0.0, 0.0, 0.25), SIDE), 0.0),
)
INSERT_KEYS = (
    Key(0.00, -2, np.eye(4), 0.0),  # -2: the demonstration's own arbitrary start pose
    Key(0.50, -2, np.eye(4), 0.0),
    Key(0.75, 0, PRE_INSERT, 0.0),
    Key(0.88, 0, INSERT, 0.0),
    Key(0.92, 0, INSERT, 1.0),
    Key(1.00, 0, PRE_INSERT, 1.0),
)
#: the generators by name (shared.tasks.SYNTHETIC_GENERATORS lists the same names for the task files)
SKILL_KEYS = {
    "place": GRASP_AND_PLACE_KEYS,
    "pour": GRASP_AND_POUR_KEYS,
    "insert": INSERT_KEYS,
}


def generator_for(name: str) -> str:
    """The generator ``name`` is, or the one the task ``name`` declares (``synthetic:`` in its file,
    from the task registry); ValueError lists what there is."""
    if name in SKILL_KEYS:
        return name
    from shared.tasks import TaskError, registry

    try:
        reg = registry()
        spec = reg.get(name) if name in reg else None
    except TaskError:
        reg, spec = None, None
    if spec is not None and spec.synthetic is not None:
        return spec.synthetic
    tasks = synthetic_tasks(reg)
    raise ValueError(
        f"unknown synthetic skill {name!r}; generators: {', '.join(SKILL_KEYS)}"
        + (f"; tasks with one: {', '.join(tasks)}" if tasks else "")
    )


def synthetic_tasks(reg: TaskRegistry | None = None) -> tuple[str, ...]:
    """The registry's tasks whose file names a synthetic generator (``synthetic:``), in order."""
    if reg is None:
        from shared.tasks import TaskError, registry

        try:
            reg = registry()
        except TaskError:
            return ()
    return tuple(n for n, t in reg.tasks.items() if t.synthetic is not None)


def _min_jerk(u: FloatArray) -> FloatArray:
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def random_object_pose(
    rng: np.random.Generator,
    centre: tuple[float, float, float],
    spread: float = 0.12,
    tilt_deg: float = 25.0,
    yaw_deg: float = 60.0,
) -> FloatArray:
    """A 4×4 object pose near ``centre``: random xy offset, yaw, and tilt about a random horizontal axis."""
    yaw = np.deg2rad(rng.uniform(-yaw_deg, yaw_deg))
    axis = rng.normal(size=2)
    axis = np.array([axis[0], axis[1], 0.0]) / np.linalg.norm(axis)
    tilt = np.deg2rad(tilt_deg) * rng.uniform(0.6, 1.0) if tilt_deg > 0 else 0.0
    R = rotation_about(axis, tilt) @ rotation_about([0.0, 0.0, 1.0], yaw)
    p = np.array(centre, dtype=float) + np.array(
        [rng.uniform(-spread, spread), rng.uniform(-spread, spread), 0.0]
    )
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def scripted_demo(
    keys: tuple[Key, ...],
    frames: list[FloatArray],
    duration: float = 10.0,
    rate: float = 100.0,
    start: FloatArray | None = None,
    rng: np.random.Generator | None = None,
    noise_m: float = 0.0005,
    noise_deg: float = 1.0,
    names: tuple[str, ...] | None = None,
) -> Demonstration:
    """A demonstration through ``keys`` with the objects at ``frames`` (4×4 each)."""
    rng = rng or np.random.default_rng(0)
    key_T = []
    for k in keys:
        if k.frame == -1:
            key_T.append(k.T)
        elif k.frame == -2:
            key_T.append(start if start is not None else k.T)
        else:
            key_T.append(frames[k.frame] @ k.T)
    # one small rigid perturbation per key (how a person never repeats a pose exactly)
    perturbed = []
    for T in key_T:
        dR = Rotation.from_rotvec(np.deg2rad(noise_deg) * rng.normal(size=3) / np.sqrt(3)).as_matrix()
        Tn = T.copy()
        Tn[:3, :3] = T[:3, :3] @ dR
        Tn[:3, 3] = T[:3, 3] + noise_m * rng.normal(size=3)
        perturbed.append(Tn)
    n = int(round(duration * rate)) + 1
    t = np.linspace(0.0, duration, n)
    s = t / duration
    pos = np.empty((n, 3))
    quat = np.empty((n, 4))
    grip = np.empty(n)
    ks = np.array([k.s for k in keys])
    for i in range(len(keys) - 1):
        lo, hi = ks[i], ks[i + 1]
        mask = (s >= lo) & ((s < hi) | ((i == len(keys) - 2) & (s <= hi)))
        u = _min_jerk((s[mask] - lo) / (hi - lo))
        A, B = perturbed[i], perturbed[i + 1]
        pos[mask] = A[:3, 3] + u[:, None] * (B[:3, 3] - A[:3, 3])
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([A[:3, :3], B[:3, :3]])))
        quat[mask] = slerp(u).as_quat()
        grip[mask] = keys[i].gripper + u * (keys[i + 1].gripper - keys[i].gripper)
    frame_poses = np.stack([matrix_to_pose(F) for F in frames])
    return Demonstration.create(
        t,
        np.concatenate([pos, quat], axis=1),
        frame_poses,
        grip,
        frame_names=names or tuple(f"object_{i + 1}" for i in range(len(frames))),
    )


def make_skill_demos(
    skill: str,
    n_demos: int = 4,
    seed: int = 0,
    duration: float = 10.0,
    rate: float = 100.0,
    tilt_deg: float | None = None,
) -> tuple[list[Demonstration], list[list[FloatArray]]]:
    """``n_demos`` demonstrations of one scripted skill (a generator's name or a task's that
    declares one, :func:`generator_for`) and the object poses (4×4) used for each."""
    rng = np.random.default_rng(seed)
    shape = generator_for(skill)
    keys = SKILL_KEYS[shape]
    demos, scenes = [], []
    for _ in range(n_demos):
        if shape == "place":
            tilt = 25.0 if tilt_deg is None else tilt_deg
            frames = [
                random_object_pose(rng, (0.55, 0.25, 0.05), tilt_deg=tilt),
                random_object_pose(rng, (0.55, -0.25, 0.05), tilt_deg=tilt),
            ]
            start = None
        elif shape == "pour":
            tilt = 0.0 if tilt_deg is None else tilt_deg
            frames = [
                random_object_pose(rng, (0.55, 0.25, 0.05), tilt_deg=tilt, yaw_deg=0.0),
                random_object_pose(rng, (0.55, -0.25, 0.05), tilt_deg=tilt, yaw_deg=0.0),
            ]
            start = None
        else:  # insert
            frames = [
                random_object_pose(rng, (0.60, 0.0, 0.05), tilt_deg=0.0 if tilt_deg is None else tilt_deg)
            ]
            R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
            start = local_pose(tuple(HOME + rng.uniform(-0.25, 0.25, 3)), R)
        demos.append(scripted_demo(keys, frames, duration, rate, start=start, rng=rng))
        scenes.append(frames)
    return demos, scenes


def expected_pose(frame_T: FloatArray, local_T: FloatArray) -> FloatArray:
    """Base-frame 4×4 pose of a frame-relative key pose."""
    return frame_T @ local_T


def pose_matrix(pose7: FloatArray) -> FloatArray:
    return pose_to_matrix(pose7)
