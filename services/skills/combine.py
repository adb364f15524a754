"""Combining skills (thesis 4.4): frames from several TP-KMPs, covariance manipulation, compatibility.

A combined skill is a TP-KMP whose local KMPs come from other skills, in a given order
(frame order = the order in which the motion should use them). Fusion arbitrates between
frames by their covariances, so the combination only does what is meant when, at every
time, one frame is clearly more confident than the others.

Covariance manipulation (for frames that do not satisfy that on their own): the N
reference points are split into P equal consecutive regions; each is shrunk by a 5 %
buffer at both ends (none at the very start and end of the trajectory); over the N_g
points of a manipulated region a cosine profile γ(i) = ½(1 + cos(π(2i − N_g)/N_g)) builds
the mask Γ = γ ⊗ γ and the scale ρ = 1 + (ρ_max − 1)Γ (ρ_max = 30). The first region holds
its maximum from the start to its centre, the last from its centre to the end. Frame p's
reference covariances are divided by ρ in its own region and multiplied by ρ in every other
manipulated region (with a block-diagonal Σ, point n scales by ρ[n, n]); then its KMP is
retrained on the manipulated database.

Compatibility (whether frames combine as they are, need manipulation, or cannot) is
:mod:`services.skills.compatibility`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .demonstration import shrink_covariances
from .errors import SkillError
from .frames import GRIPPER
from .gmr import gmr
from .kmp import KMP
from .tpkmp import FrameModel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

POSE_DIMS = tuple(range(GRIPPER))  # 0..8: position and 6D rotation


# ---------------------------------------------------------------------------------------
# Covariance manipulation
# ---------------------------------------------------------------------------------------


def region_bounds(n_points: int, n_frames: int) -> list[tuple[int, int]]:
    """P equal consecutive index regions ``[lo, hi)`` covering ``0..N``."""
    edges = np.round(np.linspace(0, n_points, n_frames + 1)).astype(int)
    return [(int(edges[j]), int(edges[j + 1])) for j in range(n_frames)]


def manipulated_regions(n_points: int, n_frames: int, buffer: float = 0.05) -> list[tuple[int, int]]:
    """Regions shrunk by ``buffer`` of their length at both ends, except the trajectory's start and end."""
    out = []
    for j, (lo, hi) in enumerate(region_bounds(n_points, n_frames)):
        b = int(round(buffer * (hi - lo)))
        out.append((lo + (b if j > 0 else 0), hi - (b if j < n_frames - 1 else 0)))
    return out


def cosine_profile(n_g: int, hold_start: bool = False, hold_end: bool = False) -> FloatArray:
    """γ(i) = ½(1 + cos(π(2i − N_g)/N_g)), i = 0..N_g−1: 1 at the centre, 0 at the edges.

    ``hold_start`` keeps the maximum from the start to the centre (first region),
    ``hold_end`` from the centre to the end (last region).
    """
    if n_g <= 0:
        return np.zeros(0)
    i = np.arange(n_g, dtype=np.float64)
    gamma = 0.5 * (1.0 + np.cos(np.pi * (2.0 * i - n_g) / n_g))
    if hold_start:
        gamma[i <= n_g / 2.0] = 1.0
    if hold_end:
        gamma[i >= n_g / 2.0] = 1.0
    return gamma


def scale_mask(
    n_g: int, rho_max: float = 30.0, hold_start: bool = False, hold_end: bool = False
) -> FloatArray:
    """ρ = 1 + (ρ_max − 1) γ ⊗ γ, the N_g × N_g scale of one manipulated region."""
    gamma = cosine_profile(n_g, hold_start, hold_end)
    return 1.0 + (rho_max - 1.0) * np.outer(gamma, gamma)


def manipulation_factors(
    n_points: int, n_frames: int, rho_max: float = 30.0, buffer: float = 0.05
) -> FloatArray:
    """Per-frame, per-point factors (P, N) applied to the reference covariances Σ̂_n.

    Frame p: ``1/ρ[n, n]`` in its own manipulated region, ``ρ[n, n]`` in the others, 1 in buffers.
    """
    if rho_max < 1.0:
        raise SkillError(f"rho_max must be at least 1, got {rho_max}")
    if not 0.0 <= buffer < 0.5:
        raise SkillError(f"buffer must lie in [0, 0.5), got {buffer}")
    factors = np.ones((n_frames, n_points))
    if n_frames < 2:
        return factors  # one frame: nothing to arbitrate
    for j, (lo, hi) in enumerate(manipulated_regions(n_points, n_frames, buffer)):
        rho = np.diag(scale_mask(hi - lo, rho_max, hold_start=(j == 0), hold_end=(j == n_frames - 1)))
        for p in range(n_frames):
            factors[p, lo:hi] = 1.0 / rho if p == j else rho
    return factors


def frame_on_grid(frame: FrameModel, n_points: int, cov_shrinkage: float = 0.0) -> FrameModel:
    """The frame with its reference database at ``linspace(0, 1, n_points)`` (re-regressed from its GMM)."""
    grid = np.linspace(0.0, 1.0, n_points)
    if frame.kmp.s_.shape == grid.shape and np.allclose(frame.kmp.s_, grid, atol=1e-12):
        return frame
    if frame.gmm is None:
        raise SkillError(
            f"frame {frame.name!r} has {frame.kmp.n_points_} reference points and no mixture to "
            f"re-sample it at {n_points}"
        )
    mu, sigma = shrink_covariances(*gmr(frame.gmm, grid), cov_shrinkage)
    k = frame.kmp
    kmp = KMP(k.kernel, k.length_scale, k.kernel_variance, k.lam, k.lam_c, k.jitter).fit(grid, mu, sigma)
    return FrameModel(
        kmp=kmp, gmm=frame.gmm, name=frame.name, source=frame.source, manipulated=frame.manipulated
    )


def _refit(frame: FrameModel, sigma: FloatArray, manipulated: bool) -> FrameModel:
    k = frame.kmp
    kmp = KMP(k.kernel, k.length_scale, k.kernel_variance, k.lam, k.lam_c, k.jitter).fit(k.s_, k.mu_, sigma)
    return FrameModel(kmp=kmp, gmm=frame.gmm, name=frame.name, source=frame.source, manipulated=manipulated)


def _common_grid(frames: Sequence[FrameModel]) -> int:
    N = frames[0].kmp.n_points_
    if any(f.kmp.n_points_ != N or not np.array_equal(f.kmp.s_, frames[0].kmp.s_) for f in frames):
        raise SkillError("frames must share their reference inputs (put them on one grid first)")
    return N


def manipulate_frames(
    frames: Sequence[FrameModel], rho_max: float = 30.0, buffer: float = 0.05
) -> list[FrameModel]:
    """Each frame retrained on its reference database with covariances scaled by the manipulation."""
    frames = list(frames)
    N = _common_grid(frames)
    factors = manipulation_factors(N, len(frames), rho_max, buffer)
    return [_refit(f, f.kmp.sigma_ * factors[p][:, None, None], True) for p, f in enumerate(frames)]


#: Largest factor by which gripper arbitration inflates a frame's gripper variance.
GRIPPER_MAX_FACTOR = 1e6


def gripper_arbitration(sigmas: Sequence[FloatArray]) -> list[FloatArray]:
    """Reference covariances whose gripper follows the frame most certain of the pose.

    Beyond the thesis (its TP-KMP has no gripper output). The gripper opening is the same
    data in every frame of a skill, so in a combination every frame is equally sure of *its
    own* gripper profile and the product of Gaussians would average, e.g., an insertion
    skill's "closed from the start" into a grasp that must arrive open. Here each frame's
    gripper variance at point n is multiplied by ``v_p(n) / min_q v_q(n)``, where ``v`` is
    the geometric mean of the frame's pose variances there (capped at 1e6): the frame that
    owns the pose owns the gripper. The gripper–pose cross-covariances are removed (they
    describe one skill's timing, which a combination re-times); the blocks stay positive
    definite.
    """
    S = np.stack(sigmas)  # (P, N, O, O)
    pose = np.einsum("pnii->pni", S)[:, :, list(POSE_DIMS)]
    v = np.exp(np.mean(np.log(np.maximum(pose, 1e-300)), axis=2))  # (P, N)
    factor = np.minimum(v / v.min(axis=0, keepdims=True), GRIPPER_MAX_FACTOR)
    out = []
    for p in range(S.shape[0]):
        sig = S[p].copy()
        sig[:, GRIPPER, :GRIPPER] = 0.0
        sig[:, :GRIPPER, GRIPPER] = 0.0
        sig[:, GRIPPER, GRIPPER] *= factor[p]
        out.append(sig)
    return out


def combine_frames(
    frames: Sequence[FrameModel],
    manipulate: bool,
    n_points: int | None = None,
    rho_max: float = 30.0,
    buffer: float = 0.05,
    cov_shrinkage: float = 0.0,
    gripper_follows_pose: bool = True,
) -> list[FrameModel]:
    """Frames for a combined TP-KMP: on one grid, manipulated if asked, gripper arbitrated.

    With ``manipulate=False`` and ``gripper_follows_pose=False`` the frames are taken exactly
    as they are. Otherwise each frame is retrained once on its modified reference database.
    """
    frames = list(frames)
    if not frames:
        raise SkillError("a combination needs at least one frame")
    N = int(n_points or max(f.kmp.n_points_ for f in frames))
    on_grid = [frame_on_grid(f, N, cov_shrinkage) for f in frames]
    P = len(on_grid)
    if P < 2 or not (manipulate or gripper_follows_pose):
        return on_grid
    _common_grid(on_grid)
    sigmas = [f.kmp.sigma_ for f in on_grid]
    if manipulate:
        factors = manipulation_factors(N, P, rho_max, buffer)
        sigmas = [sig * factors[p][:, None, None] for p, sig in enumerate(sigmas)]
    if gripper_follows_pose:
        sigmas = gripper_arbitration(sigmas)
    return [_refit(f, sig, manipulate or f.manipulated) for f, sig in zip(on_grid, sigmas, strict=True)]
