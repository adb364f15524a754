"""Task frames and the output space of a TP-KMP: the 10-D output layout, frame poses checked
and turned into the maps ``M``, ``b`` (see :mod:`services.skills.tpkmp` for the maths), and
the product of Gaussians that fuses the frames' predictions."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared.geometry import matrix_to_quat, quat_to_matrix, sixd_to_matrix

from .errors import FrameError, NumericalError

FloatArray = NDArray[np.float64]


OUTPUT_DIM = 10
POSITION = slice(0, 3)
ROTATION = slice(3, 9)
GRIPPER = 9
#: Output groups for reports: (name, indices).
OUTPUT_GROUPS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("position", (0, 1, 2)),
    ("rotation_x_axis", (3, 4, 5)),
    ("rotation_y_axis", (6, 7, 8)),
    ("gripper", (9,)),
)
OUTPUT_LABELS = ("x", "y", "z", "r1x", "r1y", "r1z", "r2x", "r2y", "r2z", "gripper")


def check_frame_poses(frames: ArrayLike, n_frames: int | None = None, what: str = "frames") -> FloatArray:
    """Frame poses as a (P, 7) array; wrong count, shape, NaN or zero quaternion raise :class:`FrameError`."""
    try:
        arr = np.asarray(frames, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FrameError(f"{what}: frame poses must be numbers ({exc})") from None
    if arr.ndim == 1 and arr.shape == (7,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 7:
        raise FrameError(
            f"{what}: each frame pose must be 7 numbers [x, y, z, qx, qy, qz, qw], got shape {arr.shape}"
        )
    if n_frames is not None and arr.shape[0] != n_frames:
        raise FrameError(
            f"{what}: the skill has {n_frames} frame(s) but {arr.shape[0]} frame pose(s) were given"
        )
    if not np.all(np.isfinite(arr)):
        raise FrameError(
            f"{what}: frame pose {int(np.argwhere(~np.isfinite(arr))[0][0])} contains NaN or inf"
        )
    qn = np.linalg.norm(arr[:, 3:7], axis=1)
    if np.any(qn < 1e-9):
        raise FrameError(f"{what}: frame {int(np.argmax(qn < 1e-9))} has a zero quaternion")
    return arr


def frame_maps(frames: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``M`` (P, 10, 10) and ``b`` (P, 10) of frame poses (P, 7)."""
    f = check_frame_poses(frames)
    A = quat_to_matrix(f[:, 3:7])
    P = f.shape[0]
    M = np.zeros((P, OUTPUT_DIM, OUTPUT_DIM))
    for k in range(3):
        M[:, 3 * k : 3 * k + 3, 3 * k : 3 * k + 3] = A
    M[:, GRIPPER, GRIPPER] = 1.0
    b = np.zeros((P, OUTPUT_DIM))
    b[:, POSITION] = f[:, :3]
    return M, b


def to_local(zeta: FloatArray, M: FloatArray, b: FloatArray) -> FloatArray:
    """``Mᵀ (ζ − b)`` for rows of ``zeta`` (T, 10)."""
    return (zeta - b) @ M


def outputs_to_poses(mean: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rotation matrices (N, 3, 3), poses (N, 7) and gripper (N,) from fused outputs (N, 10)."""
    R = sixd_to_matrix(mean[:, ROTATION])
    poses = np.concatenate([mean[:, POSITION], matrix_to_quat(R)], axis=1)
    return R, poses, np.clip(mean[:, GRIPPER], 0.0, 1.0)


def precision_from_cov(cov: FloatArray) -> FloatArray:
    """Precisions of a stack of covariances through their Cholesky factors (symmetric by construction)."""
    try:
        L = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        L = np.empty_like(cov)
        eye = np.eye(cov.shape[-1])
        for n in range(cov.shape[0]):
            scale = float(np.trace(cov[n])) / cov.shape[-1]
            for jitter in (0.0, 1e-12, 1e-10, 1e-8, 1e-6):
                try:
                    L[n] = np.linalg.cholesky(cov[n] + jitter * scale * eye)
                    break
                except np.linalg.LinAlgError:
                    continue
            else:
                raise NumericalError(f"predicted covariance at point {n} is not positive definite") from None
    Linv = np.linalg.inv(L)  # triangular factor of a 10×10 block
    return np.matmul(np.swapaxes(Linv, 1, 2), Linv)


def product_of_gaussians(means: ArrayLike, covs: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Fuse P Gaussians per time step: means (P, N, O), covs (P, N, O, O) -> (N, O), (N, O, O)."""
    mu = np.asarray(means, dtype=np.float64)
    S = np.asarray(covs, dtype=np.float64)
    P, N, O = mu.shape
    prec = precision_from_cov(S.reshape(P * N, O, O)).reshape(P, N, O, O)
    lam = prec.sum(axis=0)
    eta = np.einsum("pnij,pnj->ni", prec, mu)
    return solve_information(lam, eta)


def solve_information(lam: FloatArray, eta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Mean (N, O) and covariance (N, O, O) from summed precisions ``Λ`` and information
    vectors ``η``: ``Σ = Λ⁻¹`` (symmetrised: the inverse of a symmetric sum drifts in the last
    bits), ``μ = Σ η``."""
    cov: FloatArray = np.linalg.inv(lam).astype(np.float64, copy=False)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    return np.einsum("nij,nj->ni", cov, eta), cov


def fuse_in_base(
    M: FloatArray, b: FloatArray, precs: FloatArray, infos: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Product of the frames' Gaussians in the base frame from local precisions and information vectors.

    ``Λ_p = M_p Λ̃_p M_pᵀ`` and ``Λ_p μ_p = M_p η̃_p + Λ_p b_p`` (M orthogonal), so each time
    step needs one batched inverse of ``Σ_p Λ_p``: ``Σ̄ = (Σ_p Λ_p)⁻¹``, ``μ̄ = Σ̄ Σ_p Λ_p μ_p``.
    """
    Mt = np.swapaxes(M, 1, 2)
    lam_p = np.matmul(np.matmul(M[:, None], precs), Mt[:, None])  # (P, N, O, O)
    eta_p = np.einsum("pij,pnj->pni", M, infos) + np.einsum("pnij,pj->pni", lam_p, b)
    lam = lam_p.sum(axis=0)
    eta = eta_p.sum(axis=0)
    return solve_information(lam, eta)
