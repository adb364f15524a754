"""Kernelized movement primitive (thesis 3.1): mean and covariance from a reference database.

Given the reference database ``{s_n, μ_n, Σ_n}`` (N points, O outputs, usually from GMR)
and a kernel ``k``, with ``K = [k(s_i, s_j) I_O]`` (N·O × N·O), ``Σ = blockdiag(Σ_1..Σ_N)``:

- mean (eq. 3.21):        ``E[ζ(s*)] = k* (K + λ Σ)⁻¹ μ``
- covariance (eq. 3.27):  ``D[ζ(s*)] = N/λ_c · (k(s*, s*) I − k* (K + λ_c Σ)⁻¹ k*ᵀ)``

``λ`` (mean) and ``λ_c`` (covariance) are separate parameters; ``λ_c`` defaults to ``λ``.
The ``N/λ_c`` scale is kept: it is what makes the covariances of different frames
comparable when a TP-KMP fuses them.

Cost: for the Matérn kernel (the default) training is a Kalman smoother over the reference
inputs (:mod:`.markov`): the Matérn 5/2 GP is a three-state Markov chain, so the same α, mean
and covariance cost O(N) instead of the dense O((N·O)³) (N = 1000: 0.3 s per frame, dense
19 s), and a covariance at other queries runs the chain with them as unobserved times. The
squared-exponential kernel has no finite state-space form and is solved densely (and any
kernel with ``solver="dense"``): ``K + λΣ`` factorised once by Cholesky (with a jitter retry),
``α = (K + λΣ)⁻¹ μ`` by a solve, and ``L_c⁻¹`` (LAPACK ``trtri``) for the covariance term, so a
covariance at any query is ``k** − ‖L_c⁻¹ k*ᵀ‖²`` with one matrix product, never a solve
against an explicit inverse of ``K + λΣ``. Either way the predictions at the reference inputs
are computed once at training time and cached.
"""

from __future__ import annotations

from typing import Any, Literal, cast

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from .blas import limited_blas
from .errors import NumericalError, SkillError
from .kernels import KERNEL_CODES, KERNEL_NAMES, Kernel, KernelName
from .markov import Chain

FloatArray = NDArray[np.float64]
Solver = Literal["auto", "dense", "markov"]


def _check_database(
    s: ArrayLike, mu: ArrayLike, sigma: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    s = np.asarray(s, dtype=np.float64).reshape(-1)
    mu = np.asarray(mu, dtype=np.float64)
    sigma = np.asarray(sigma, dtype=np.float64)
    N = s.shape[0]
    if N < 1:
        raise SkillError("a KMP needs at least one reference point")
    if mu.ndim != 2 or mu.shape[0] != N:
        raise SkillError(f"reference means must have shape (N={N}, O), got {mu.shape}")
    O = mu.shape[1]
    if sigma.shape != (N, O, O):
        raise SkillError(f"reference covariances must have shape ({N}, {O}, {O}), got {sigma.shape}")
    for name, arr in (("inputs", s), ("means", mu), ("covariances", sigma)):
        if not np.all(np.isfinite(arr)):
            raise SkillError(f"reference {name} contain NaN or infinite values")
    if not np.allclose(sigma, np.swapaxes(sigma, 1, 2), rtol=1e-8, atol=1e-12):
        raise SkillError("reference covariances must be symmetric")
    try:
        np.linalg.cholesky(sigma)
    except np.linalg.LinAlgError:
        bad = [n for n in range(N) if np.min(np.linalg.eigvalsh(sigma[n])) <= 0]
        raise SkillError(
            f"reference covariances must be positive definite (not at points {bad[:10]})"
        ) from None
    return s, mu, sigma


class KMP:
    """Kernelized movement primitive over a one-dimensional input (normalised time).

    Parameters
    ----------
    kernel, length_scale, kernel_variance:
        The kernel ``k`` (``"matern52"`` default, or ``"squared_exponential"``), its
        length scale ℓ (0.1) and variance h (1).
    lam, lam_c:
        Regularisation of the mean (λ, default 0.1) and of the covariance (λ_c, default λ).
    jitter:
        Relative diagonal jitter tried first when a Cholesky factorisation fails; it grows
        tenfold per retry.
    solver:
        ``"auto"`` (default) solves by Kalman smoothing (:mod:`.markov`, O(N)) for the
        Matérn kernel and densely for the squared exponential, which has no finite
        state-space form; ``"dense"`` forces the dense Cholesky (the reference the tests
        compare against); ``"markov"`` requires the Matérn kernel.
    """

    def __init__(
        self,
        kernel: KernelName = "matern52",
        length_scale: float = 0.1,
        kernel_variance: float = 1.0,
        lam: float = 0.1,
        lam_c: float | None = None,
        jitter: float = 1e-12,
        solver: Solver = "auto",
    ) -> None:
        self.kernel = kernel
        self.length_scale = length_scale
        self.kernel_variance = kernel_variance
        self.lam = lam
        self.lam_c = lam_c
        self.jitter = jitter
        self.solver = solver
        self._linv_c: FloatArray | None = None

    # -- helpers --------------------------------------------------------------------------
    @property
    def kernel_(self) -> Kernel:
        return Kernel(self.kernel, float(self.length_scale), float(self.kernel_variance))

    @property
    def lam_c_(self) -> float:
        return float(self.lam if self.lam_c is None else self.lam_c)

    @property
    def markov_(self) -> bool:
        """Whether this KMP is solved by Kalman smoothing rather than densely."""
        if self.solver == "dense":
            return False
        if self.solver == "markov" or self.solver == "auto":
            return self.kernel == "matern52"
        raise SkillError(f"unknown KMP solver {self.solver!r}; use 'auto', 'dense' or 'markov'")

    def _check_params(self) -> None:
        self.kernel_  # validates the kernel parameters  # noqa: B018
        if self.solver == "markov" and self.kernel != "matern52":
            raise SkillError("the 'markov' KMP solver needs the matern52 kernel")
        self.markov_  # validates the solver  # noqa: B018
        for name, value in (("lam", self.lam), ("lam_c", self.lam_c_)):
            if not (np.isfinite(value) and value > 0):
                raise SkillError(f"{name} must be positive, got {value}")

    def _factor(self, lam: float) -> FloatArray:
        """Lower Cholesky factor of ``K + lam Σ`` (jitter retried), factorised in place."""
        s, sigma = self.s_, self.sigma_
        N, O = sigma.shape[0], sigma.shape[1]
        Kmat = self.kernel_(s, s)
        idx = np.arange(N)
        scale = float(np.mean(np.diag(Kmat))) + lam * float(np.mean(np.einsum("nii->n", sigma))) / O
        jitter = 0.0
        for _ in range(8):
            B4 = np.zeros((N, O, N, O))
            for a in range(O):
                B4[:, a, :, a] = Kmat  # K ⊗ I_O without np.kron's temporaries
            B4[idx, :, idx, :] += lam * sigma
            base = B4.reshape(N * O, N * O)
            if jitter:
                base[np.diag_indices(N * O)] += jitter * scale
            try:
                return scipy.linalg.cholesky(base, lower=True, overwrite_a=True, check_finite=False)
            except np.linalg.LinAlgError:
                jitter = self.jitter if jitter == 0.0 else jitter * 10.0
        raise NumericalError(
            "K + λΣ is not positive definite even with jitter; the reference database is degenerate"
        )

    def _inverse_factor(self) -> FloatArray:
        """``L_c⁻¹`` for the covariance term, computed on first use after loading."""
        linv_c = getattr(self, "_linv_c", None)
        if linv_c is None:
            L = self._factor(self.lam_c_)
            linv, info = scipy.linalg.lapack.dtrtri(L, lower=1, overwrite_c=1)
            if info != 0:
                raise NumericalError(f"triangular inverse failed (LAPACK info {info})")
            linv_c = self._linv_c = np.asarray(linv)
        return linv_c

    # -- training -------------------------------------------------------------------------
    def fit(self, s: ArrayLike, mu: ArrayLike, sigma: ArrayLike) -> KMP:
        """Learn from a reference database: inputs ``(N,)``, means ``(N, O)``, covariances ``(N, O, O)``."""
        with limited_blas():
            return self._fit(s, mu, sigma)

    def _fit(self, s: ArrayLike, mu: ArrayLike, sigma: ArrayLike) -> KMP:
        self._check_params()
        self.s_, self.mu_, self.sigma_ = _check_database(s, mu, sigma)
        if self.markov_:
            return self._fit_markov()
        N, O = self.mu_.shape
        L = self._factor(float(self.lam))
        self.alpha_ = scipy.linalg.cho_solve((L, True), self.mu_.reshape(-1), check_finite=False).reshape(
            N, O
        )
        if self.lam_c_ == float(self.lam):
            linv, info = scipy.linalg.lapack.dtrtri(L, lower=1, overwrite_c=1)
            if info != 0:
                raise NumericalError(f"triangular inverse failed (LAPACK info {info})")
            self._linv_c = np.asarray(linv)
        else:
            self._linv_c = None
        del L
        self.ref_mean_ = self.kernel_(self.s_, self.s_) @ self.alpha_
        self.ref_cov_ = self._reference_covariance()
        return self

    def _chain(self, lam: float, q: FloatArray | None = None) -> Chain:
        """Kalman smoother over the reference inputs (measured, noise ``lam Σ``), then ``q`` (not)."""
        N, O = self.mu_.shape
        M = 0 if q is None else q.shape[0]
        times = self.s_ if q is None else np.concatenate([self.s_, q])
        R = lam * self.sigma_
        if q is not None:
            R = np.concatenate([R, np.repeat(np.eye(O)[None], M, axis=0)])
        return Chain(times, np.arange(N + M) < N, R, float(self.length_scale), float(self.kernel_variance))

    def _fit_markov(self) -> KMP:
        """Training by Kalman smoothing: the same α, reference mean and covariance, O(N).

        ``α = (λΣ)⁻¹ (μ − Kα)`` subtracts two nearly equal numbers where a reference
        variance is tiny, so α is refined: the residual ``μ − (K + λΣ) α`` (one O(N²·O)
        product with the kernel matrix) is solved again on the same smoother gains until it
        reaches the rounding floor of forming it. Measured: one refinement on real skills
        (residual 8e-9 → 1e-13, the dense Cholesky's 2e-13), two or three on a random
        database with variances down to 1e-10 (5e-4 → 1e-8, dense 1e-8).
        """
        N, O = self.mu_.shape
        lam, lam_c = float(self.lam), self.lam_c_
        chain = self._chain(lam)
        noise = lam * self.sigma_
        fmean = chain.mean(self.mu_)
        alpha = np.linalg.solve(noise, (self.mu_ - fmean)[:, :, None])[:, :, 0]
        Kmat = self.kernel_(self.s_, self.s_)
        best = np.inf
        for _ in range(4):
            Ka = Kmat @ alpha
            resid = self.mu_ - Ka - np.einsum("nij,nj->ni", noise, alpha)
            size = float(np.max(np.abs(resid)))
            # the rounding floor of forming the residual itself: below it, refining is noise
            floor = 8.0 * np.finfo(np.float64).eps * N * float(np.max(np.abs(self.mu_)) + np.max(np.abs(Ka)))
            if size <= floor or size >= 0.5 * best:
                break
            best = size
            alpha = alpha + np.linalg.solve(noise, (resid - chain.mean(resid))[:, :, None])[:, :, 0]
        self.alpha_ = alpha
        self.ref_mean_ = fmean
        fcov = chain.cov if lam_c == lam else self._chain(lam_c).cov
        cov = (N / lam_c) * fcov
        self.ref_cov_ = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        self._linv_c = None
        return self

    def _reference_covariance(self) -> FloatArray:
        """Covariance at the reference inputs from the diagonal blocks of ``B_c⁻¹`` only.

        With ``B_c = K + λ_c Σ`` and the query inputs equal to the database's,
        ``K B_c⁻¹ K = K − λ_c Σ + λ_c² Σ B_c⁻¹ Σ``, so eq. 3.27 becomes
        ``D_n = N (Σ_n − λ_c Σ_n [B_c⁻¹]_nn Σ_n)``: the diagonal blocks of ``B_c⁻¹``
        (a batched product of column blocks of ``L_c⁻¹``) replace the ``k* B_c⁻¹ k*ᵀ`` products.
        """
        N, O = self.mu_.shape
        linv = self._inverse_factor()
        binv = np.empty((N, O, O))
        for n in range(N):  # [B_c⁻¹]_nn = (L_c⁻¹)_{:,n}ᵀ (L_c⁻¹)_{:,n}; rows above block n are zero
            col = linv[n * O :, n * O : (n + 1) * O]
            binv[n] = col.T @ col
        S = self.sigma_
        cov = N * (S - self.lam_c_ * np.matmul(np.matmul(S, binv), S))
        return 0.5 * (cov + np.swapaxes(cov, 1, 2))

    def _check_fitted(self) -> None:
        if not hasattr(self, "alpha_"):
            raise SkillError("KMP is not fitted yet; call fit(s, mu, sigma) first")

    @property
    def n_points_(self) -> int:
        return int(self.s_.shape[0])

    @property
    def n_outputs_(self) -> int:
        return int(self.mu_.shape[1])

    # -- prediction -----------------------------------------------------------------------
    def predict(self, s_query: ArrayLike, return_cov: bool = True) -> tuple[FloatArray, FloatArray | None]:
        """Mean ``(M, O)`` and covariance ``(M, O, O)`` at the query inputs ``(M,)``."""
        self._check_fitted()
        q = np.asarray(s_query, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(q)):
            raise SkillError("KMP query inputs contain NaN or infinite values")
        if q.shape == self.s_.shape and np.array_equal(q, self.s_):
            return self.ref_mean_.copy(), (self.ref_cov_.copy() if return_cov else None)
        if not return_cov:
            return self.kernel_(q, self.s_) @ self.alpha_, None
        with limited_blas():
            return self._predict_uncached(q)

    def _predict_uncached(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        kern = self.kernel_
        N, O = self.mu_.shape
        M = q.shape[0]
        kq = kern(q, self.s_)  # (M, N)
        mean = kq @ self.alpha_
        if self.markov_:
            # the query times join the chain unobserved; their smoothed covariance is
            # k** − k* (K + λ_c Σ)⁻¹ k*ᵀ
            cov = (N / self.lam_c_) * self._chain(self.lam_c_, q).cov[N:]
            return mean, 0.5 * (cov + np.swapaxes(cov, 1, 2))
        linv = self._inverse_factor().reshape(N * O, N, O)
        # V[:, m, b] = L_c⁻¹ (k_m ⊗ I)[:, b]  (the kernel's Kronecker structure: O products of (NO×N)(N×M))
        V = np.tensordot(linv, kq, axes=([1], [1]))  # (NO, O, M)
        Vm = np.ascontiguousarray(np.transpose(V, (2, 0, 1)))  # (M, NO, O)
        quad = np.matmul(np.swapaxes(Vm, 1, 2), Vm)  # (M, O, O)
        cov = (N / self.lam_c_) * (kern.diag(q)[:, None, None] * np.eye(O)[None] - quad)
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        del M
        return mean, cov

    # -- via-points (KMP modulation) -----------------------------------------------------
    def with_via_points(
        self,
        s: ArrayLike,
        mu: ArrayLike,
        sigma: ArrayLike | None = None,
        replace_tol: float | None = None,
    ) -> KMP:
        """A new KMP whose database also holds desired points (small covariance = hard constraint).

        A via-point within ``replace_tol`` of an existing input replaces it (default: half
        the smallest spacing of the database); otherwise it is appended.
        """
        self._check_fitted()
        sv = np.asarray(s, dtype=np.float64).reshape(-1)
        O = self.n_outputs_
        muv = np.asarray(mu, dtype=np.float64).reshape(len(sv), O)
        if sigma is None:
            sigv = np.repeat(1e-6 * np.eye(O)[None], len(sv), axis=0)
        else:
            sigv = np.asarray(sigma, dtype=np.float64)
            if sigv.ndim == 2:
                sigv = np.repeat(sigv[None], len(sv), axis=0)
        _check_database(sv, muv, sigv)
        s_db, mu_db, sig_db = self.s_.copy(), self.mu_.copy(), self.sigma_.copy()
        if replace_tol is None:
            gaps = np.diff(np.sort(s_db))
            replace_tol = 0.5 * float(np.min(gaps)) if len(gaps) and np.min(gaps) > 0 else 0.0
        keep = np.ones(len(s_db), dtype=bool)
        for x in sv:
            d = np.abs(s_db - x)
            j = int(np.argmin(d))
            if d[j] <= replace_tol:
                keep[j] = False
        s_new = np.concatenate([s_db[keep], sv])
        order = np.argsort(s_new, kind="stable")
        new = KMP(
            self.kernel,
            self.length_scale,
            self.kernel_variance,
            self.lam,
            self.lam_c,
            self.jitter,
            self.solver,
        )
        return new.fit(
            s_new[order],
            np.concatenate([mu_db[keep], muv])[order],
            np.concatenate([sig_db[keep], sigv])[order],
        )

    # -- persistence (numbers only) -------------------------------------------------------
    def get_state(self) -> dict[str, FloatArray]:
        """Arrays that restore this fitted KMP without refactorising (``from_state``)."""
        self._check_fitted()
        hyper = np.array(
            [
                self.lam,
                self.lam_c_,
                self.length_scale,
                self.kernel_variance,
                KERNEL_CODES[self.kernel],
                self.jitter,
            ],
            dtype=np.float64,
        )
        return {
            "s": self.s_,
            "mu": self.mu_,
            "sigma": self.sigma_,
            "alpha": self.alpha_,
            "ref_mean": self.ref_mean_,
            "ref_cov": self.ref_cov_,
            "hyper": hyper,
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> KMP:
        try:
            hyper = np.asarray(state["hyper"], dtype=np.float64)
            code = int(hyper[4])
            if code not in KERNEL_NAMES or hyper.shape != (6,):
                raise SkillError(f"unknown kernel code {code}")
            kmp = cls(
                cast(KernelName, KERNEL_NAMES[code]),
                float(hyper[2]),
                float(hyper[3]),
                float(hyper[0]),
                float(hyper[1]),
                float(hyper[5]),
            )
            kmp._check_params()
            kmp.s_, kmp.mu_, kmp.sigma_ = _check_database(state["s"], state["mu"], state["sigma"])
            N, O = kmp.mu_.shape
            kmp.alpha_ = np.asarray(state["alpha"], dtype=np.float64).reshape(N, O)
            kmp.ref_mean_ = np.asarray(state["ref_mean"], dtype=np.float64).reshape(N, O)
            kmp.ref_cov_ = np.asarray(state["ref_cov"], dtype=np.float64).reshape(N, O, O)
        except KeyError as exc:
            raise SkillError(f"KMP state lacks {exc.args[0]!r}") from None
        except ValueError as exc:
            if isinstance(exc, SkillError):
                raise
            raise SkillError(f"KMP state is inconsistent: {exc}") from None
        for name in ("alpha_", "ref_mean_", "ref_cov_"):
            if not np.all(np.isfinite(getattr(kmp, name))):
                raise SkillError(f"KMP state {name[:-1]} contains NaN or infinite values")
        kmp._linv_c = None
        return kmp
