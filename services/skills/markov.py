"""The KMP solve for the Matérn 5/2 kernel in O(N) instead of O((N·O)³): Kalman smoothing.

A Matérn ν = 5/2 process over one input is exactly the first component of a three-state
linear SDE (f, f', f'') (Hartikainen & Särkkä 2010), so on sorted inputs the GP prior is a
Markov chain with transition ``A(Δ)`` and process noise ``Q(Δ)``, both closed form. The
KMP's ``K = [k(s_i, s_j) I_O]`` shares one kernel across the O outputs (``A ⊗ I_O``), and
``λΣ = blockdiag(λΣ_1..λΣ_N)`` is the observation noise of a measurement of f at each
reference input. Then, exactly (no approximation, only a different order of operations):

- ``K (K + λΣ)⁻¹ μ`` is the smoothed mean of f at the inputs (the KMP's reference mean),
- ``K − K (K + λΣ)⁻¹ K`` (its diagonal blocks) is the smoothed covariance of f,
- ``α = (K + λΣ)⁻¹ μ = (λΣ)⁻¹ (μ − K α)`` block by block,
- at an unobserved query time the smoother gives ``k** − k* (K + λΣ)⁻¹ k*ᵀ``.

The Kalman filter and Rauch–Tung–Striebel smoother run on a 3·O = 30 dimensional state,
one step per input: O(N·(3O)³) work and O(N·(3O)²) memory, against the dense path's
(N·O)³/3 Cholesky and its (N·O)² matrix (800 MB at N = 1000). Measured on this 2-core
machine under load (1-minute load 2–5): N = 1000, O = 10 in 0.3–0.4 s per frame where the
dense factorisation and triangular inverse took 19 s; N = 150 in ~0.04 s (dense 0.15–0.3 s).
The results agree with the dense solve to 1e-13 (means, real skills) and 1e-8 relative
(random databases with variances down to 1e-10), tests/skills/test_scaling.py.

The state is scaled to ``(f, f'/λ, f''/λ²)`` with ``λ = √5/ℓ`` so its stationary covariance
has entries of order ``h`` whatever the length scale, which keeps the 30×30 solves well
conditioned.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from .errors import NumericalError

_posv = scipy.linalg.lapack.dposv

FloatArray = NDArray[np.float64]

_SQRT5 = float(np.sqrt(5.0))


def matern52_transitions(
    gaps: FloatArray, length_scale: float, variance: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Scaled-state transition ``A (G, 3, 3)``, process noise ``Q (G, 3, 3)`` and ``P∞ (3, 3)``.

    ``F + λI`` is nilpotent (F's characteristic polynomial is (x + λ)³), so
    ``exp(FΔ) = e^{−λΔ} (I + NΔ + N²Δ²/2)`` with ``N = F + λI``; ``Q = P∞ − A P∞ Aᵀ``.
    """
    lam = _SQRT5 / float(length_scale)
    h = float(variance)
    # the SDE in the scaled state x̃ = (f, f'/λ, f''/λ²): F̃ = λ [[0,1,0],[0,0,1],[-1,-3,-3]]
    n0 = lam * np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [-1.0, -3.0, -2.0]])
    pinf = h * np.array([[1.0, 0.0, -1.0 / 3.0], [0.0, 1.0 / 3.0, 0.0], [-1.0 / 3.0, 0.0, 1.0]])
    d = np.asarray(gaps, dtype=np.float64).reshape(-1, 1, 1)
    A = np.exp(-lam * d) * (np.eye(3)[None] + n0[None] * d + (n0 @ n0)[None] * (0.5 * d * d))
    Q = pinf[None] - A @ pinf @ np.swapaxes(A, 1, 2)
    Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
    return A, Q, pinf


def _kron_eye(a: FloatArray, n: int) -> FloatArray:
    """``a[g] ⊗ I_n`` for a stack ``a (G, k, k)``, shape ``(G, k·n, k·n)``."""
    G, k = a.shape[0], a.shape[1]
    out = np.zeros((G, k, n, k, n))
    idx = np.arange(n)
    out[:, :, idx, :, idx] = a[None]  # advanced indices first: shape (n, G, k, k)
    return out.reshape(G, k * n, k * n)


def _spd_solve(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a⁻¹ b`` for a symmetric positive definite ``a`` (LAPACK posv, no Python-level checks);
    falls back to a pivoted LU solve when ``a`` is not numerically positive definite."""
    _, x, info = _posv(a, b, lower=0, overwrite_a=0, overwrite_b=0)
    if info == 0:
        return np.asarray(x)
    try:
        return np.asarray(np.linalg.solve(a, b))
    except np.linalg.LinAlgError:
        raise NumericalError("Kalman smoother: singular covariance") from None


class Chain:
    """The Kalman filter and RTS smoother's gains for a set of events, reusable for any data.

    ``times (E,)`` are the events (any order, repeats allowed); where ``observed[e]`` the
    event measures f with noise covariance ``R[e]`` (rows of ``R`` for unobserved events are
    ignored). The prior is the zero-mean Matérn 5/2 GP with one kernel per output, as in
    ``K = [k(s_i, s_j) I_O]``. The covariances and gains do not depend on the measured
    values, so they are computed once here and :meth:`mean` is only matrix-vector products
    (what the KMP's iterative refinement of α calls again).
    """

    def __init__(
        self,
        times: FloatArray,
        observed: NDArray[np.bool_],
        R: FloatArray,
        length_scale: float,
        variance: float,
    ) -> None:
        E, O = R.shape[0], R.shape[1]
        self.order = order = np.argsort(times, kind="stable")
        self.observed = observed[order]
        A3, Q3, pinf3 = matern52_transitions(np.diff(times[order]), length_scale, variance)
        D = 3 * O
        self.O = O
        self.A = _kron_eye(A3, O)  # (E-1, D, D): A ⊗ I_O
        Qf = _kron_eye(Q3, O)
        self.G = np.zeros((E, D, O))  # Kalman gains (zero where nothing is observed)
        self.J = np.empty((max(E - 1, 0), D, D))  # smoother gains
        P_pred = np.empty((E, D, D))
        P_filt = np.empty((E, D, D))
        P = _kron_eye(pinf3[None], O)[0]
        # (A ⊗ I_O) M is A applied to M's rows grouped in three blocks of O: a (3 × 3)(3 × ·)
        # product instead of a (3O × 3O) one; for symmetric P, A P Aᵀ = A (A P)ᵀ
        a3, Ql, obs = list(A3), list(Qf), self.observed.tolist()
        for i, e in enumerate(order.tolist()):
            if i > 0:
                a = a3[i - 1]
                X = (a @ P.reshape(3, -1)).reshape(D, D)
                P = (a @ X.T.reshape(3, -1)).reshape(D, D) + Ql[i - 1]
            P_pred[i] = P
            if obs[i]:
                # Kalman gain Gᵀ = S⁻¹ P[:O, :] with S = P_ff + R symmetric positive definite
                Gt = _spd_solve(P[:O, :O] + R[e], P[:O, :])
                self.G[i] = Gt.T
                P = P - Gt.T @ P[:O, :]
                P = 0.5 * (P + P.T)
            P_filt[i] = P
        cov = np.empty((E, O, O))
        Ps = P
        cov[order[-1]] = Ps[:O, :O]
        for i in range(E - 2, -1, -1):
            Pp = P_pred[i + 1]
            # J = P_i Aᵀ P⁻_{i+1}⁻¹, by a solve against the (symmetric) predicted covariance
            J = self.J[i] = _spd_solve(Pp, (a3[i] @ P_filt[i].reshape(3, -1)).reshape(D, D)).T
            Ps = P_filt[i] + J @ (Ps - Pp) @ J.T
            Ps = 0.5 * (Ps + Ps.T)
            cov[order[i]] = Ps[:O, :O]
        if not np.all(np.isfinite(cov)):
            raise NumericalError("Kalman smoother produced NaN or infinite values")
        self.cov = cov
        # the mean filter's transition (I − G_i H) A_{i−1}, with H selecting f (the first O states)
        T = self.A - np.matmul(self.G[1:], self.A[:, :O, :])
        self._T = list(T)
        self._Jl = list(self.J)

    def mean(self, y: FloatArray) -> FloatArray:
        """Smoothed mean ``(E, O)`` of f at every event, given the measurements ``y (E, O)``.

        The filter is the affine recursion ``m_i = T_i m_{i−1} + G_i y_i`` and the smoother
        ``m̂_i = J_i m̂_{i+1} + (m_i − J_i A_i m_i)``: the data terms are batched, the loops are
        one 30×30 matrix-vector product per step (≈ 0.3 ms for N = 150).
        """
        order, O = self.order, self.O
        E = len(order)
        u = np.einsum("edo,eo->ed", self.G, y[order])  # G_i y_i (zero where unobserved)
        m_filt = np.empty((E, 3 * O))
        m = m_filt[0] = u[0]
        for i, (T, ui) in enumerate(zip(self._T, u[1:], strict=True), start=1):
            m = m_filt[i] = T @ m + ui
        out = np.empty((E, O))
        if E > 1:
            m_pred = np.einsum("eij,ej->ei", self.A, m_filt[:-1])  # A_i m_i
            c = m_filt[:-1] - np.einsum("eij,ej->ei", self.J, m_pred)
            ms = m
            sm = np.empty((E, 3 * O))
            sm[-1] = ms
            for i in range(E - 2, -1, -1):
                ms = sm[i] = self._Jl[i] @ ms + c[i]
            out[order] = sm[:, :O]
        else:
            out[order] = m_filt[:, :O]
        return out
