"""Gaussian mixture model fitted by EM, the first stage of a KMP (thesis eq. 3.1).

Why our own and not scikit-learn's: the skill engine needs a seeding that makes a skill
reproducible bit for bit from the same demonstrations (time-binned initialisation as in
pbdlib, or k-means++ from a fixed seed), a covariance floor so no component collapses on
near-identical demonstrations, and nothing beyond numpy/scipy.

Log-densities go through the Cholesky factor of each covariance (a triangular solve per
component, never an inverse), and responsibilities through log-sum-exp so points far from
every component do not underflow to 0/0.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_triangular

from .errors import SkillError

FloatArray = NDArray[np.float64]

_LOG_2PI = float(np.log(2.0 * np.pi))


def cholesky_with_jitter(cov: FloatArray, floor: float) -> FloatArray:
    """Lower Cholesky factor of one covariance; adds growing multiples of ``floor`` on failure."""
    jitter = 0.0
    for _ in range(8):
        try:
            return np.asarray(np.linalg.cholesky(cov + jitter * np.eye(cov.shape[0])), dtype=np.float64)
        except np.linalg.LinAlgError:
            jitter = floor if jitter == 0.0 else jitter * 10.0
    raise SkillError("a mixture component's covariance is not positive definite even with jitter")


def logsumexp(a: FloatArray, axis: int = -1, keepdims: bool = False) -> FloatArray:
    """``log Σ exp(a)`` along ``axis`` without overflow or 0/0 (rows of -inf give -inf)."""
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return out if keepdims else np.squeeze(out, axis=axis)


def batched_cholesky(covs: FloatArray, floor: float) -> FloatArray:
    """Lower Cholesky factors of a stack of covariances; a failing one is retried with jitter."""
    try:
        return np.asarray(np.linalg.cholesky(covs), dtype=np.float64)
    except np.linalg.LinAlgError:
        return np.stack([cholesky_with_jitter(c, floor) for c in covs])


def gaussian_log_density(X: FloatArray, mean: FloatArray, chol: FloatArray) -> FloatArray:
    """``log N(x | mean, L Lᵀ)`` for every row of ``X`` given the lower factor ``L``."""
    z = solve_triangular(chol, (X - mean).T, lower=True, check_finite=False)
    maha = np.einsum("ij,ij->j", z, z)
    log_det = 2.0 * np.sum(np.log(np.diag(chol)))
    return -0.5 * (X.shape[1] * _LOG_2PI + log_det + maha)


class GaussianMixture:
    """Full-covariance Gaussian mixture fitted by expectation-maximisation.

    Parameters
    ----------
    n_components:
        Number of Gaussians C (the thesis uses 26).
    max_iter, tol:
        EM stops after ``max_iter`` iterations (50) or when the mean log-likelihood per sample
        improves by less than ``tol`` (1e-3). Demonstrations lie on smooth curves, so the
        likelihood keeps creeping up as components shrink onto them (down to the floor);
        stopping at 50 iterations cost nothing in accuracy on the synthetic grasp-and-place
        (200 samples per demonstration; worst novel-scene error 1.1 / 3.1 mm at 15 and 30
        iterations, 0.8 / 4.5 mm at 100).
    reg_covar:
        Added to every covariance diagonal after each M-step: the floor (≥ 1e-6·I by
        default) that keeps components of near-identical demonstrations from collapsing.
    init:
        ``"time_bins"`` splits the samples, ordered by the first column (the time input
        of a KMP), into C bins of equal count; ``"kmeans"`` runs k-means++ seeded by ``seed``.
    seed:
        Seed of the k-means initialisation (the time-binned one needs no randomness).
    """

    def __init__(
        self,
        n_components: int = 26,
        *,
        max_iter: int = 50,
        tol: float = 1e-3,
        reg_covar: float = 1e-6,
        init: Literal["time_bins", "kmeans"] = "time_bins",
        seed: int = 0,
    ) -> None:
        self.n_components = n_components
        self.max_iter = max_iter
        self.tol = tol
        self.reg_covar = reg_covar
        self.init = init
        self.seed = seed

    # -- fitted attributes: weights_ (C,), means_ (C, D), covariances_ (C, D, D),
    #    converged_, n_iter_, lower_bound_ (mean log-likelihood per sample)

    def fit(self, X: ArrayLike) -> GaussianMixture:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[0] == 0:
            raise SkillError(f"GaussianMixture.fit needs a 2-D array of samples, got shape {X.shape}")
        if not np.all(np.isfinite(X)):
            raise SkillError("GaussianMixture.fit: the data contain NaN or infinite values")
        C = int(self.n_components)
        if C < 1:
            raise SkillError(f"n_components must be at least 1, got {C}")
        if X.shape[0] < C:
            raise SkillError(f"{C} mixture components need at least {C} samples, got {X.shape[0]}")
        if self.reg_covar <= 0:
            raise SkillError("reg_covar must be positive (it is the covariance floor)")

        moments = _second_moments(X)
        weights, means, covs = self._initialise(X, moments)
        prev = -np.inf
        self.converged_ = False
        n_iter = 0
        for n_iter in range(1, self.max_iter + 1):  # noqa: B007 - n_iter is reported
            log_resp, ll = self._e_step(X, weights, means, covs, moments)
            weights, means, covs = self._m_step(X, np.exp(log_resp), means, covs, moments)
            if abs(ll - prev) < self.tol:
                self.converged_ = True
                break
            prev = ll
        self.weights_, self.means_, self.covariances_ = weights, means, covs
        self.n_iter_ = n_iter
        self.lower_bound_ = float(self.score(X))
        return self

    def _initialise(
        self, X: FloatArray, moments: tuple[FloatArray, FloatArray, FloatArray] | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        n, d = X.shape
        C = self.n_components
        if self.init == "time_bins":
            order = np.argsort(X[:, 0], kind="stable")
            labels = np.empty(n, dtype=np.int64)
            for c, idx in enumerate(np.array_split(order, C)):
                labels[idx] = c
        elif self.init == "kmeans":
            labels = _kmeans_labels(X, C, self.seed)
        else:
            raise SkillError(f"unknown GMM init {self.init!r}; use 'time_bins' or 'kmeans'")
        resp = np.zeros((n, C))
        resp[np.arange(n), labels] = 1.0
        return self._m_step(X, resp, np.zeros((C, d)), np.repeat(np.eye(d)[None], C, axis=0), moments)

    def _e_step(
        self,
        X: FloatArray,
        weights: FloatArray,
        means: FloatArray,
        covs: FloatArray,
        moments: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    ) -> tuple[FloatArray, float]:
        log_p = self._weighted_log_prob(X, weights, means, covs, moments)
        log_norm = logsumexp(log_p, axis=1)
        return log_p - log_norm[:, None], float(np.mean(log_norm))

    def _weighted_log_prob(
        self,
        X: FloatArray,
        weights: FloatArray,
        means: FloatArray,
        covs: FloatArray,
        moments: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    ) -> FloatArray:
        """``log π_c + log N(x_i | μ_c, Σ_c)`` for all samples and components at once, shape (n, C).

        The Mahalanobis terms come from the samples' (centred) outer products, which EM
        computes once: ``(x−μ)ᵀΛ(x−μ) = vec(x xᵀ)·vec(Λ) − 2 xᵀΛμ + μᵀΛμ`` is one
        (n × D²)(D² × C) product and an (n × D)(D × C) one, with no (n, C, D) temporaries
        (measured 0.7 → 0.34 ms per E-step for 400 samples, D = 11, C = 26). With the samples
        centred the terms cancel to ~1e-10 of the largest log-density (tests/skills/test_gmm_gmr.py).
        """
        chol = batched_cholesky(covs, self.reg_covar)
        # precisions Λ_c = U_cᵀ U_c from the inverse factor U_c = L_c⁻¹ (a batched inverse of
        # the D×D triangle is ~8x faster than batched solves at this size and equally stable)
        prec_chol = np.linalg.inv(chol)
        lam = np.matmul(np.swapaxes(prec_chol, 1, 2), prec_chol)
        C, D = means.shape
        centre, Xc, outer = _second_moments(X) if moments is None else moments
        m = means - centre
        lm = np.einsum("cij,cj->ci", lam, m)
        maha = outer @ lam.reshape(C, D * D).T
        maha -= 2.0 * (Xc @ lm.T)
        maha += np.einsum("ci,ci->c", m, lm)[None, :]
        log_det = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
        with np.errstate(divide="ignore"):
            log_w = np.log(weights)
        return log_w[None, :] - 0.5 * (X.shape[1] * _LOG_2PI + log_det[None, :] + maha)

    def _m_step(
        self,
        X: FloatArray,
        resp: FloatArray,
        old_means: FloatArray,
        old_covs: FloatArray,
        moments: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        n, d = X.shape
        nk = resp.sum(axis=0)
        alive = nk > 1e-8 * n  # a component with (almost) no responsibility keeps its parameters
        safe_nk = np.where(alive, nk, 1.0)
        # second moments by one product over the outer products of the (globally centred)
        # samples: E_c[x xᵀ] − μ_c μ_cᵀ, far cheaper than C weighted (n × D) products; the
        # outer products depend only on X, so EM computes them once (``moments``)
        centre, Xc, outer = _second_moments(X) if moments is None else moments
        mean_c = (resp.T @ Xc) / safe_nk[:, None]
        covs = (resp.T @ outer).reshape(-1, d, d) / safe_nk[:, None, None] - mean_c[:, :, None] * mean_c[
            :, None, :
        ]
        means = np.where(alive[:, None], mean_c + centre, old_means)
        covs = 0.5 * (covs + np.swapaxes(covs, 1, 2)) + self.reg_covar * np.eye(d)[None]
        covs = np.where(alive[:, None, None], covs, old_covs)
        weights = np.maximum(nk, 1e-300) / n
        return weights / weights.sum(), means, covs

    # -- inference ------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "means_"):
            raise SkillError("GaussianMixture is not fitted yet; call fit(X) first")

    def score_samples(self, X: ArrayLike) -> FloatArray:
        """Log-density of each sample under the mixture."""
        self._check_fitted()
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        return np.asarray(
            logsumexp(self._weighted_log_prob(X, self.weights_, self.means_, self.covariances_), axis=1)
        )

    def score(self, X: ArrayLike) -> float:
        """Mean log-likelihood per sample."""
        return float(np.mean(self.score_samples(X)))

    def predict_proba(self, X: ArrayLike) -> FloatArray:
        self._check_fitted()
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        log_resp, _ = self._e_step(X, self.weights_, self.means_, self.covariances_)
        return np.exp(log_resp)

    @classmethod
    def from_params(cls, weights: ArrayLike, means: ArrayLike, covariances: ArrayLike) -> GaussianMixture:
        """A fitted mixture from stored parameters (a loaded skill)."""
        w = np.asarray(weights, dtype=np.float64)
        m = np.asarray(means, dtype=np.float64)
        c = np.asarray(covariances, dtype=np.float64)
        if w.ndim != 1 or m.shape[0] != w.shape[0] or c.shape != (w.shape[0], m.shape[1], m.shape[1]):
            raise SkillError(
                f"inconsistent mixture parameters: weights {w.shape}, means {m.shape}, covs {c.shape}"
            )
        gmm = cls(n_components=len(w))
        gmm.weights_, gmm.means_, gmm.covariances_ = w, m, c
        gmm.converged_, gmm.n_iter_, gmm.lower_bound_ = True, 0, float("nan")
        return gmm


def _second_moments(X: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centre of the samples, the centred samples and their flattened outer products (n, D²)."""
    n, d = X.shape
    centre = X.mean(axis=0)
    Xc = X - centre
    return centre, Xc, (Xc[:, :, None] * Xc[:, None, :]).reshape(n, d * d)


def _kmeans_labels(X: FloatArray, k: int, seed: int, n_iter: int = 50) -> NDArray[np.int64]:
    """Lloyd's k-means from a k-means++ start drawn with a fixed seed (features standardised)."""
    rng = np.random.default_rng(seed)
    scale = X.std(axis=0)
    Z = X / np.where(scale > 0, scale, 1.0)
    centres = np.empty((k, Z.shape[1]))
    centres[0] = Z[rng.integers(len(Z))]
    d2 = np.sum((Z - centres[0]) ** 2, axis=1)
    for i in range(1, k):
        total = d2.sum()
        idx = rng.integers(len(Z)) if total <= 0 else rng.choice(len(Z), p=d2 / total)
        centres[i] = Z[idx]
        d2 = np.minimum(d2, np.sum((Z - centres[i]) ** 2, axis=1))
    labels = np.zeros(len(Z), dtype=np.int64)
    for _ in range(n_iter):
        dist = np.sum(Z**2, axis=1)[:, None] - 2 * Z @ centres.T + np.sum(centres**2, axis=1)[None]
        new = np.argmin(dist, axis=1)
        if np.array_equal(new, labels) and _ > 0:
            break
        labels = new
        for i in range(k):
            members = Z[labels == i]
            if len(members):
                centres[i] = members.mean(axis=0)
    # every component must own at least one sample: give empty ones the farthest points
    counts = np.bincount(labels, minlength=k)
    for empty in np.flatnonzero(counts == 0):
        dist = np.min(np.sum((Z[:, None, :] - centres[None]) ** 2, axis=2), axis=1)
        j = int(np.argmax(dist))
        labels[j] = empty
        centres[empty] = Z[j]
    return labels
