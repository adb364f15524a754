"""Task frames and the output space of a TP-KMP: the 10-D output layout, frame poses checked
and turned into the maps ``M``, ``b`` (see :mod:`services.skills.tpkmp` for the maths), and
the product of Gaussians that fuses the frames' predictions."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared.geometry import matrix_to_quat, quat_to_matrix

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


def frame_maps(frames: ArrayLike, checked: bool = False) -> tuple[FloatArray, FloatArray]:
    """``M`` (P, 10, 10) and ``b`` (P, 10) of frame poses (P, 7).

    ``checked=True``: the poses already came through :func:`check_frame_poses` (a
    prediction's hot path checks them once, not twice).
    """
    f = np.asarray(frames, dtype=np.float64) if checked else check_frame_poses(frames)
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


_EPS = 1e-12


def _gram_schmidt(a: FloatArray, b: FloatArray) -> FloatArray:
    """:func:`shared.geometry.sixd_to_matrix` for rows (N, 3) with fewer array operations
    (a prediction's hot path: ~40 µs instead of ~100 µs for N = 150); the same numbers."""
    na = np.sqrt(np.einsum("ij,ij->i", a, a))
    if na.min() < _EPS:
        raise NumericalError("predicted 6D rotation has a zero first column")
    e1 = a / na[:, None]
    b = b - np.einsum("ij,ij->i", e1, b)[:, None] * e1
    nb = np.sqrt(np.einsum("ij,ij->i", b, b))
    if nb.min() < _EPS:
        raise NumericalError("predicted 6D rotation has parallel columns")
    e2 = b / nb[:, None]
    R = np.empty((a.shape[0], 3, 3))
    R[:, :, 0] = e1
    R[:, :, 1] = e2
    R[:, 0, 2] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    R[:, 1, 2] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    R[:, 2, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    return R


def outputs_to_poses(mean: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rotation matrices (N, 3, 3), poses (N, 7) and gripper (N,) from fused outputs (N, 10)."""
    R = _gram_schmidt(mean[:, 3:6], mean[:, 6:9])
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


def _sweep_inverse(x: FloatArray) -> FloatArray:
    """``−x⁻¹`` in place for a stack ``(O, O, N)`` of symmetric positive definite matrices.

    Goodnight's sweep over every pivot, vectorised over the stack: pivots of a positive
    definite matrix stay positive, so no pivoting is needed and it is as stable as a
    Cholesky-based inverse. The stack index is last so every elementwise step runs over N
    contiguous numbers (with it first numpy's inner loops are only O long, ~10× slower).
    A pivot that is not positive and finite raises :class:`NumericalError`.
    """
    O = x.shape[0]
    pivots = np.empty((O, x.shape[2]))
    buf = np.empty_like(x)
    for k in range(O):
        d = pivots[k] = x[k, k].copy()
        row = x[k] / d
        np.multiply(x[:, k, None, :], row[None], out=buf)
        x -= buf
        x[k] = row
        x[:, k] = row
        x[k, k] = -1.0 / d
    if not (np.all(pivots > 0.0) and np.all(np.isfinite(pivots))):
        raise NumericalError("a fused precision is not positive definite")
    return x


def spd_inverse(a: FloatArray) -> FloatArray:
    """Inverses of a stack ``(N, O, O)`` of symmetric positive definite matrices, symmetrised.

    For N = 150, O = 10: ~0.2 ms (best of many runs on this machine) where numpy's batched
    ``inv`` (one LAPACK LU per matrix) took 0.5 ms.
    """
    x = _sweep_inverse(np.ascontiguousarray(np.transpose(np.asarray(a, dtype=np.float64), (1, 2, 0))))
    out = np.transpose(x, (2, 0, 1))
    return -0.5 * (out + np.swapaxes(out, 1, 2))


def solve_information(lam: FloatArray, eta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Mean (N, O) and covariance (N, O, O) from summed precisions ``Λ`` and information
    vectors ``η``: ``Σ = Λ⁻¹`` (symmetrised: the inverse of a symmetric sum drifts in the last
    bits), ``μ = Σ η``."""
    O = lam.shape[-1]
    lam_t = np.ascontiguousarray(np.transpose(lam, (1, 2, 0))).reshape(O * O, -1)
    return _solve_information_t(lam_t, np.ascontiguousarray(eta.T))


def _solve_information_t(lam_t: FloatArray, eta_t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`solve_information` on the stack-last layout: ``Λ`` (O·O, N), ``η`` (O, N)."""
    O, N = eta_t.shape
    x = _sweep_inverse(lam_t.reshape(O, O, N))  # −Σ, (O, O, N)
    x += np.swapaxes(x, 0, 1)  # symmetrise while the stack index is still contiguous
    x *= -0.5
    mean = (x * eta_t[None, :, :]).sum(axis=1).T
    return np.ascontiguousarray(mean), np.ascontiguousarray(np.transpose(x, (2, 0, 1)))


def stack_last(precs: FloatArray, infos: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Local precisions (P, N, O, O) and information vectors (P, N, O) in the layout
    :func:`fuse_in_base_t` takes: (P, O·O, N) and (P, O, N)."""
    P, N, O = infos.shape
    return (
        np.ascontiguousarray(np.transpose(precs, (0, 2, 3, 1))).reshape(P, O * O, N),
        np.ascontiguousarray(np.transpose(infos, (0, 2, 1))),
    )


def fuse_in_base(
    M: FloatArray, b: FloatArray, precs: FloatArray, infos: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Product of the frames' Gaussians in the base frame from local precisions (P, N, O, O)
    and information vectors (P, N, O); see :func:`fuse_in_base_t`."""
    return fuse_in_base_t(M, b, *stack_last(precs, infos))


def fuse_in_base_t(
    M: FloatArray, b: FloatArray, precs_t: FloatArray, infos_t: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Product of the frames' Gaussians in the base frame, local precisions (P, O·O, N) and
    information vectors (P, O, N) stored with the time step last (:func:`stack_last`).

    ``Λ_p = M_p Λ̃_p M_pᵀ`` and ``Λ_p μ_p = M_p (η̃_p + Λ̃_p M_pᵀ b_p)`` (M orthogonal), so each
    time step needs one inverse of ``Σ_p Λ_p``: ``Σ̄ = (Σ_p Λ_p)⁻¹``, ``μ̄ = Σ̄ Σ_p Λ_p μ_p``.
    With the time step last, rotating all N precisions of a frame is one (O × O)(O × O·N)
    product and O (O × O)(O × N) ones, the information one (O × O)(O × N) — no strided copies
    and no N small products (measured N = 150, P = 2: fuse 0.6 → 0.3 ms best case), and the
    sweep inverse wants this layout anyway.
    """
    P, O, N = infos_t.shape
    lam = np.zeros((O * O, N))
    eta = np.zeros((O, N))
    for p in range(P):
        # Y[i, l, n] = (M Λ̃_n)[i, l] by one product over the (O, O·N) stack; then M on the
        # second axis: Z[i] = M Y[i], so Z[i, j, n] = (M Λ̃_n Mᵀ)[i, j]
        Y = (M[p] @ precs_t[p].reshape(O, O * N)).reshape(O, O, N)
        lam += np.matmul(M[p], Y).reshape(O * O, N)
        c = M[p].T @ b[p]
        eta += M[p] @ (infos_t[p] + (c @ precs_t[p].reshape(O, O * N)).reshape(O, N))
    return _solve_information_t(lam, eta)
