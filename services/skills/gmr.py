"""Gaussian mixture regression: the probabilistic reference trajectory of a KMP (thesis eq. 3.2).

Conditioning the joint mixture over ``[s, ζ]`` on the input ``s`` gives, per query, a
mixture of conditional Gaussians; it is collapsed to one Gaussian by moment matching
(law of total covariance). Responsibilities are normalised in log space so a query far
from every component still gets finite weights instead of 0/0 = NaN.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import SkillError
from .gmm import GaussianMixture, cholesky_with_jitter, gaussian_log_density, logsumexp

FloatArray = NDArray[np.float64]


def gmr(
    gmm: GaussianMixture,
    inputs: ArrayLike,
    in_dims: Sequence[int] = (0,),
    out_dims: Sequence[int] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Conditional mean ``(M, O)`` and covariance ``(M, O, O)`` of ``out_dims`` given ``in_dims``.

    ``inputs`` is ``(M,)`` for a one-dimensional input (time) or ``(M, I)``.
    """
    if not hasattr(gmm, "means_"):
        raise SkillError("GMR needs a fitted GaussianMixture")
    means, covs, weights = gmm.means_, gmm.covariances_, gmm.weights_
    D = means.shape[1]
    i_idx = np.asarray(list(in_dims), dtype=np.int64)
    o_idx = (
        np.asarray([d for d in range(D) if d not in set(i_idx.tolist())], dtype=np.int64)
        if out_dims is None
        else np.asarray(list(out_dims), dtype=np.int64)
    )
    x = np.asarray(inputs, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[1] != len(i_idx):
        raise SkillError(f"GMR inputs must have {len(i_idx)} column(s), got shape {np.shape(inputs)}")
    if not np.all(np.isfinite(x)):
        raise SkillError("GMR inputs contain NaN or infinite values")

    C, M, O = len(weights), x.shape[0], len(o_idx)
    log_h = np.empty((M, C))
    cond_mu = np.empty((C, M, O))
    cond_cov = np.empty((C, O, O))
    with np.errstate(divide="ignore"):
        log_w = np.log(weights)
    for c in range(C):
        s_ii = covs[c][np.ix_(i_idx, i_idx)]
        s_oi = covs[c][np.ix_(o_idx, i_idx)]
        s_oo = covs[c][np.ix_(o_idx, o_idx)]
        chol = cholesky_with_jitter(s_ii, 1e-12)
        log_h[:, c] = log_w[c] + gaussian_log_density(x, means[c, i_idx], chol)
        # gain = Σ_oi Σ_ii⁻¹ through two triangular solves on the factor
        gain = np.linalg.solve(chol.T, np.linalg.solve(chol, s_oi.T)).T
        cond_mu[c] = means[c, o_idx] + (x - means[c, i_idx]) @ gain.T
        cc = s_oo - gain @ s_oi.T
        cond_cov[c] = 0.5 * (cc + cc.T)
    h = np.exp(log_h - logsumexp(log_h, axis=1, keepdims=True))  # (M, C), rows sum to 1
    mu = np.einsum("mc,cmo->mo", h, cond_mu)
    second = np.einsum("mc,cop->mop", h, cond_cov) + np.einsum("mc,cmo,cmp->mop", h, cond_mu, cond_mu)
    sigma = second - mu[:, :, None] * mu[:, None, :]
    sigma = 0.5 * (sigma + np.swapaxes(sigma, 1, 2))
    return mu, sigma
