"""KMP: mean vs the GMR reference, via-points, variance away from data, covariance formulas."""

from __future__ import annotations

import numpy as np
import pytest

from services.skills.errors import SkillError
from services.skills.gmm import GaussianMixture
from services.skills.gmr import gmr
from services.skills.kernels import Kernel
from services.skills.kmp import KMP


@pytest.fixture(scope="module")
def reference():
    """A GMR reference database from 4 noisy demonstrations of a 3-output curve."""
    rng = np.random.default_rng(7)
    s = np.tile(np.linspace(0, 1, 200), 4)
    y = np.column_stack([np.sin(2 * np.pi * s), 0.3 * np.cos(3 * s), s**2])
    X = np.column_stack([s, y + 0.01 * rng.standard_normal(y.shape)])
    gmm = GaussianMixture(15).fit(X)
    sq = np.linspace(0, 1, 100)
    mu, sigma = gmr(gmm, sq)
    return sq, mu, sigma


def test_mean_reproduces_gmr_reference_at_small_lambda(reference):
    s, mu, sigma = reference
    errs = []
    for lam in (1e-1, 1e-2, 1e-4):
        kmp = KMP(lam=lam).fit(s, mu, sigma)
        m, _ = kmp.predict(s)
        errs.append(float(np.max(np.abs(m - mu))))
    assert errs[-1] < 1e-4  # outputs are O(1): 1e-4 relative
    assert errs[0] > errs[1] > errs[2]  # the regularised mean approaches the reference as λ → 0


def test_via_points_are_hit(reference):
    s, mu, sigma = reference
    kmp = KMP(lam=0.1).fit(s, mu, sigma)
    targets_s = np.array([0.237, 0.5, 0.9])  # one between grid points, two on it
    targets = np.array([[0.8, -0.2, 0.1], [0.0, 0.5, 0.5], [-1.0, 0.0, 1.2]])
    via = kmp.with_via_points(targets_s, targets, np.repeat(1e-8 * np.eye(3)[None], 3, axis=0))
    m, c = via.predict(targets_s)
    assert np.max(np.abs(m - targets)) < 1e-4
    # the rest of the trajectory still follows the demonstrations far from the via-points
    far = s < 0.1
    m_far, _ = via.predict(s[far])
    assert np.max(np.abs(m_far - mu[far])) < 0.05
    assert np.all(np.diagonal(c, axis1=1, axis2=2) < np.diagonal(kmp.predict(targets_s)[1], axis1=1, axis2=2))


def test_variance_grows_away_from_the_data(reference):
    s, mu, sigma = reference
    kmp = KMP().fit(s, mu, sigma)
    q = np.array([0.5, 1.05, 1.2, 1.5, 3.0])
    _, c = kmp.predict(q)
    v = np.trace(c, axis1=1, axis2=2)
    assert np.all(np.diff(v) > 0)
    # far away the prediction reverts to the prior N/λ · k(s, s) · I
    assert np.allclose(c[-1], len(s) / 0.1 * np.eye(3), rtol=1e-6)


def test_reference_covariance_shortcut_equals_eq_3_27(reference):
    s, mu, sigma = reference
    for lam_c in (None, 0.5):
        kmp = KMP(lam=0.1, lam_c=lam_c).fit(s, mu, sigma)
        _, direct = kmp._predict_uncached(s)  # N/λ_c (k** − k* B⁻¹ k*ᵀ) term by term
        assert np.max(np.abs(direct - kmp.ref_cov_)) <= 1e-7 * np.max(np.abs(direct))


def test_lambda_c_scales_covariance_and_not_mean(reference):
    s, mu, sigma = reference
    a = KMP(lam=0.1).fit(s, mu, sigma)
    b = KMP(lam=0.1, lam_c=1.0).fit(s, mu, sigma)
    q = np.linspace(0, 1, 33)
    assert np.allclose(a.predict(q)[0], b.predict(q)[0], atol=1e-12)
    assert not np.allclose(a.predict(q)[1], b.predict(q)[1])


def test_squared_exponential_kernel_and_state_round_trip(reference):
    s, mu, sigma = reference
    kmp = KMP(kernel="squared_exponential", length_scale=0.05).fit(s, mu, sigma)
    again = KMP.from_state(kmp.get_state())
    q = np.linspace(-0.1, 1.1, 57)
    m1, c1 = kmp.predict(q)
    m2, c2 = again.predict(q)  # refactorises lazily from the stored database
    assert np.allclose(m1, m2, atol=1e-12) and np.allclose(c1, c2, rtol=1e-9, atol=1e-12)


def test_matern_formula():
    k = Kernel("matern52", length_scale=0.1, variance=2.0)
    r = 0.05
    x = np.sqrt(5) * r / 0.1
    assert np.isclose(k([0.0], [r])[0, 0], 2.0 * (1 + x + 5 * r * r / (3 * 0.01)) * np.exp(-x))


def test_kmp_bad_input_errors(reference):
    s, mu, sigma = reference
    with pytest.raises(SkillError, match="NaN"):
        KMP().fit(s, np.where(np.arange(mu.size).reshape(mu.shape) == 5, np.nan, mu), sigma)
    with pytest.raises(SkillError, match="positive definite"):
        KMP().fit(s, mu, -sigma)
    with pytest.raises(SkillError, match="shape"):
        KMP().fit(s, mu[:-1], sigma)
    with pytest.raises(SkillError, match="lam"):
        KMP(lam=0.0).fit(s, mu, sigma)
    with pytest.raises(SkillError, match="unknown kernel"):
        KMP(kernel="cubic").fit(s, mu, sigma)  # type: ignore[arg-type]
