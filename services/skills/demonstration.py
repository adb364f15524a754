"""Demonstrations as a TP-KMP learns from them: base-frame poses, gripper and the frames'
poses, checked once at creation; resampling and covariance shrinkage of outputs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared.geometry import quat_to_sixd

from .errors import DemonstrationError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Demonstration:
    """One kinesthetic demonstration in the robot base frame.

    ``t`` (T,) seconds, strictly increasing (repeated timestamps are merged at creation,
    :func:`merge_repeated_times`); ``pose`` (T, 7) end-effector ``[x, y, z, qx, qy, qz, qw]``;
    ``gripper`` (T,) opening 0..1; ``frames`` (P, 7) object poses at the start, in object order.
    """

    t: FloatArray
    pose: FloatArray
    gripper: FloatArray
    frames: FloatArray
    frame_names: tuple[str, ...] = ()
    episode_id: str | None = None
    task: str | None = None
    #: samples dropped at creation because they repeated the previous sample's time
    repeated_samples: int = 0

    @classmethod
    def create(
        cls,
        t: ArrayLike,
        pose: ArrayLike,
        frames: ArrayLike,
        gripper: ArrayLike | None = None,
        frame_names: Sequence[str] | None = None,
        episode_id: str | None = None,
        task: str | None = None,
        label: str = "demonstration",
    ) -> Demonstration:
        """Validated demonstration; every problem raises :class:`DemonstrationError` naming it."""
        try:
            t_arr = np.asarray(t, dtype=np.float64)
            pose_arr = np.asarray(pose, dtype=np.float64)
            frames_arr = np.asarray(frames, dtype=np.float64)
            g_arr = None if gripper is None else np.asarray(gripper, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise DemonstrationError(f"{label}: not numeric arrays ({exc})") from None
        if t_arr.ndim != 1 or t_arr.shape[0] < 2:
            raise DemonstrationError(
                f"{label}: 't' must be a list of at least 2 times, got shape {t_arr.shape}"
            )
        T = t_arr.shape[0]
        if pose_arr.shape != (T, 7):
            raise DemonstrationError(
                f"{label}: 'pose' must have shape ({T}, 7) to match 't', got {pose_arr.shape}"
            )
        if g_arr is None:
            g_arr = np.ones(T)
        if g_arr.shape != (T,):
            raise DemonstrationError(
                f"{label}: 'gripper' must have {T} values to match 't', got shape {g_arr.shape}"
            )
        if frames_arr.ndim == 1 and frames_arr.shape == (7,):
            frames_arr = frames_arr[None]
        if frames_arr.ndim != 2 or frames_arr.shape[1] != 7 or frames_arr.shape[0] < 1:
            raise DemonstrationError(
                f"{label}: 'frames' must be a non-empty list of 7-number poses, got shape {frames_arr.shape}"
            )
        for name, arr in (("t", t_arr), ("pose", pose_arr), ("gripper", g_arr), ("frames", frames_arr)):
            bad = ~np.isfinite(arr)
            if np.any(bad):
                first = int(np.argwhere(bad)[0][0])
                what = "frame" if name == "frames" else "sample"
                raise DemonstrationError(
                    f"{label}: '{name}' contains NaN or infinite values (first at {what} {first})"
                )
        t_arr, pose_arr, g_arr, repeated = merge_repeated_times(t_arr, pose_arr, g_arr, label)
        qn = np.linalg.norm(pose_arr[:, 3:7], axis=1)
        if np.any(qn < 1e-6):
            raise DemonstrationError(
                f"{label}: 'pose' has a zero quaternion at sample {int(np.argmax(qn < 1e-6))}"
            )
        fn = np.linalg.norm(frames_arr[:, 3:7], axis=1)
        if np.any(fn < 1e-6):
            raise DemonstrationError(f"{label}: frame {int(np.argmax(fn < 1e-6))} has a zero quaternion")
        if np.any((g_arr < -1e-6) | (g_arr > 1 + 1e-6)):
            raise DemonstrationError(f"{label}: 'gripper' values must lie in [0, 1] (0 closed, 1 open)")
        names = (
            tuple(frame_names)
            if frame_names is not None
            else tuple(f"frame_{i + 1}" for i in range(len(frames_arr)))
        )
        if len(names) != len(frames_arr):
            raise DemonstrationError(f"{label}: {len(names)} frame names for {len(frames_arr)} frames")
        return cls(t_arr, pose_arr, np.clip(g_arr, 0.0, 1.0), frames_arr, names, episode_id, task, repeated)

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def outputs(self) -> tuple[FloatArray, FloatArray]:
        """Normalised time ``s`` (T,) in [0, 1] and outputs ``ζ`` (T, 10) in the base frame."""
        s = (self.t - self.t[0]) / (self.t[-1] - self.t[0])
        zeta = np.concatenate(
            [self.pose[:, :3], quat_to_sixd(self.pose[:, 3:7]), self.gripper[:, None]], axis=1
        )
        return s, zeta


def merge_repeated_times(
    t: FloatArray, pose: FloatArray, gripper: FloatArray, label: str = "demonstration"
) -> tuple[FloatArray, FloatArray, FloatArray, int]:
    """Real recordings repeat timestamps: keep the first sample of each run of equal times.

    The public SARA demonstrations of DLR's TP-KMP do (a sensor that publishes the same stamp
    twice, or a newer sample under a stale stamp). Keeping the first rather than averaging
    the run: the first sample is the one the stamp belongs to — a later one under the same
    stamp was taken later, so averaging would move a later pose to an earlier time — and
    averaging quaternions needs sign alignment that a duplicate never needs. Returns the
    arrays without the repeats and how many samples were dropped. Time that goes back is
    refused, naming the sample: it is a broken recording, not a repeat.
    """
    dt = np.diff(t)
    back = dt < 0
    if np.any(back):
        i = int(np.argmax(back)) + 1
        raise DemonstrationError(
            f"{label}: 't' goes back at sample {i} ({t[i]} after {t[i - 1]}); "
            "time may repeat but must not decrease"
        )
    keep = np.concatenate([[True], dt > 0])
    repeated = int(len(t) - np.count_nonzero(keep))
    if repeated == 0:
        return t, pose, gripper, 0
    if np.count_nonzero(keep) < 2:
        raise DemonstrationError(f"{label}: every sample has the same time {t[0]}; it needs at least 2 times")
    return t[keep], pose[keep], gripper[keep], repeated


def shrink_covariances(mu: FloatArray, sigma: FloatArray, beta: float) -> tuple[FloatArray, FloatArray]:
    """``(1 − β) Σ + β diag(Σ)`` per reference point: variances kept, correlations damped."""
    if beta == 0.0:
        return mu, sigma
    diag = np.einsum("nii->ni", sigma)
    out = (1.0 - beta) * sigma
    idx = np.arange(sigma.shape[1])
    out[:, idx, idx] = diag
    return mu, out


def resample(s: FloatArray, zeta: FloatArray, n: int) -> tuple[FloatArray, FloatArray]:
    """Outputs linearly interpolated at ``n`` uniform normalised times (per output column)."""
    su = np.linspace(0.0, 1.0, n)
    return su, np.stack([np.interp(su, s, zeta[:, k]) for k in range(zeta.shape[1])], axis=1)
