"""GMM (EM, seeding, floor) and GMR (conditioning, log-sum-exp guard)."""

from __future__ import annotations

import numpy as np
import pytest

from services.skills.errors import SkillError
from services.skills.gmm import GaussianMixture
from services.skills.gmr import gmr


def _curve_data(rng: np.random.Generator, n_demos: int = 4, n: int = 200, noise: float = 0.01) -> np.ndarray:
    s = np.tile(np.linspace(0, 1, n), n_demos)
    y = np.column_stack([np.sin(2 * np.pi * s), np.cos(3 * s), s**2])
    return np.column_stack([s, y + noise * rng.standard_normal(y.shape)])


def test_same_seed_same_model_bit_for_bit(rng):
    X = _curve_data(rng)
    for init in ("time_bins", "kmeans"):
        a = GaussianMixture(12, init=init, seed=3).fit(X)
        b = GaussianMixture(12, init=init, seed=3).fit(X)
        assert np.array_equal(a.means_, b.means_)
        assert np.array_equal(a.covariances_, b.covariances_)
        assert np.isclose(a.weights_.sum(), 1.0)


def test_em_never_decreases_the_likelihood_and_converges(rng):
    X = _curve_data(rng)
    bounds = [GaussianMixture(12, max_iter=k).fit(X).lower_bound_ for k in (1, 2, 5, 20, 60)]
    assert all(b1 >= b0 - 1e-9 for b0, b1 in zip(bounds, bounds[1:], strict=False))
    full = GaussianMixture(12, max_iter=500).fit(X)
    assert full.converged_ and full.lower_bound_ >= bounds[-1] - 1e-9


def test_covariance_floor_keeps_identical_samples_from_collapsing():
    s = np.tile(np.linspace(0, 1, 50), 3)
    X = np.column_stack([s, np.zeros_like(s), np.ones_like(s)])  # outputs identical in every demo
    gmm = GaussianMixture(10, reg_covar=1e-6).fit(X)
    eig = np.linalg.eigvalsh(gmm.covariances_)
    assert np.all(eig >= 1e-6 * (1 - 1e-9))
    assert np.all(np.isfinite(gmm.score_samples(X)))


def test_gmr_of_one_gaussian_is_the_analytic_conditional():
    mean = np.array([0.5, 1.0, -2.0])
    A = np.array([[0.04, 0.01, -0.02], [0.01, 0.3, 0.05], [-0.02, 0.05, 0.2]])
    gmm = GaussianMixture.from_params([1.0], mean[None], A[None])
    s = np.linspace(-1, 2, 7)
    mu, sigma = gmr(gmm, s)
    gain = A[1:, :1] / A[0, 0]
    want_mu = mean[1:] + (s[:, None] - mean[0]) * gain.T
    want_cov = A[1:, 1:] - gain @ A[:1, 1:]
    assert np.allclose(mu, want_mu, atol=1e-12)
    assert np.allclose(sigma, want_cov[None], atol=1e-12)


def test_gmr_far_from_every_component_stays_finite(rng):
    gmm = GaussianMixture(8).fit(_curve_data(rng))
    mu, sigma = gmr(gmm, np.array([-50.0, 0.5, 80.0]))  # exp(-huge) underflows without log-sum-exp
    assert np.all(np.isfinite(mu)) and np.all(np.isfinite(sigma))


def test_gmm_bad_input_errors():
    with pytest.raises(SkillError, match="NaN"):
        GaussianMixture(2).fit(np.array([[0.0, np.nan], [1.0, 2.0], [0.5, 1.0]]))
    with pytest.raises(SkillError, match="at least 26 samples"):
        GaussianMixture(26).fit(np.zeros((5, 3)))
    with pytest.raises(SkillError, match="not fitted"):
        GaussianMixture(2).score(np.zeros((2, 2)))
