"""Tests for spt_dgpq.learner.dgpq.gp: the RBF kernel and the sparse online GP (Csató-Opper).

Tolerances used below (all measured on this implementation; margins noted per test):

* exact-GP equivalence (budget=None, novelty_tol=0): |mean - exact| and |var - exact| <= 1e-10
  (measured <= 3e-14), and |Q K_B - I| <= 1e-7 (measured <= 2e-9);
* fused add+delete vs a dense transcription of the note's equations: same BV set after every
  update, predictions within 1e-8 (measured <= 4e-10 after 400 updates and ~330 deletions);
* budget 50 vs the exact GP (300 noisy points of a smooth 2-D function, held-out points):
  max |mean error| <= 0.25 and RMS <= 0.08 (worst of 10 seeds measured: 0.161 and 0.046),
  max |variance error| <= 0.15 (measured <= 0.077);
* 100k random updates: C and Q exactly symmetric (asserted to 1e-8 relative), |Q K_B - I| <=
  1e-6 (measured <= 2.5e-8), variances in [0, amplitude + 1e-9], K_B + K_B C K_B PSD.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.linalg import cho_factor, cho_solve

from spt_dgpq._errors import ConfigError
from spt_dgpq.learner.dgpq.gp import RBFKernel, SparseOnlineGP

Array = np.ndarray[Any, np.dtype[np.float64]]


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def exact_gp(
    kern: RBFKernel,
    X: Array,
    y: Array,
    Xt: Array,
    noise: float,
    prior: Callable[[Array], Array] | None = None,
) -> tuple[Array, Array]:
    """Closed-form GP posterior mean and latent variance with K + noise I."""
    p = np.zeros(len(X)) if prior is None else prior(X)
    pt = np.zeros(len(Xt)) if prior is None else prior(Xt)
    cf = cho_factor(kern(X, X) + noise * np.eye(len(X)))
    Ks = kern(Xt, X)
    mean = pt + Ks @ cho_solve(cf, y - p)
    var = kern.amplitude - np.einsum("ij,ji->i", Ks, cho_solve(cf, Ks.T))
    return mean, var


class DenseReferenceGP:
    """Straightforward dense transcription of sections 2.2 and 2.3 of the research note.

    BVs are kept in chronological order and deleted with np.delete; no fusion, no in-place
    tricks. Used to check the optimised implementation.
    """

    def __init__(
        self, dim: int, kern: RBFKernel, noise: float, budget: int, tol: float, deletion: str
    ) -> None:
        self.kern, self.noise, self.budget, self.tol, self.deletion = (
            kern,
            noise,
            budget,
            tol,
            deletion,
        )
        self.B = np.zeros((0, dim))
        self.alpha = np.zeros(0)
        self.C = np.zeros((0, 0))
        self.Q = np.zeros((0, 0))

    def update(self, x: Array, y: float) -> bool:
        amp = self.kern.amplitude
        k = self.kern(self.B, x[None])[:, 0]
        m = k @ self.alpha
        s2 = max(amp + k @ self.C @ k, 0.0)
        q = (y - m) / (s2 + self.noise)
        r = -1.0 / (s2 + self.noise)
        e = self.Q @ k
        g = max(amp - k @ e, 0.0)
        n = len(self.alpha)
        if n > 0 and g < max(self.tol, 1e-10) * amp:
            s = self.C @ k + e
            eta = 1.0 / (1.0 + g * r)
            self.alpha = self.alpha + q * eta * s
            self.C = self.C + r * eta * np.outer(s, s)
            return False
        s = np.append(self.C @ k, 1.0)
        self.alpha = np.append(self.alpha, 0.0) + q * s
        C = np.zeros((n + 1, n + 1))
        C[:n, :n] = self.C
        self.C = C + r * np.outer(s, s)
        Q = np.zeros((n + 1, n + 1))
        Q[:n, :n] = self.Q
        v = np.append(e, -1.0)
        self.Q = Q + np.outer(v, v) / g
        self.B = np.vstack([self.B, x])
        if n + 1 > self.budget:
            self._delete()
        return True

    def _delete(self) -> None:
        a, C, Q = self.alpha, self.C, self.Q
        if self.deletion == "score":
            scores = np.abs(a) / np.diag(Q)
        else:
            scores = a**2 / (np.diag(Q) + np.diag(C))
        j = int(np.argmin(scores))
        a_s, c_s, q_s = a[j], C[j, j], Q[j, j]
        Qs = np.delete(Q[:, j], j)
        Cs = np.delete(C[:, j], j)
        Cr = np.delete(np.delete(C, j, 0), j, 1)
        Qr = np.delete(np.delete(Q, j, 0), j, 1)
        ar = np.delete(a, j)
        if self.deletion == "score":
            self.alpha = ar - a_s / q_s * Qs
            self.C = (
                Cr + c_s / q_s**2 * np.outer(Qs, Qs) - (np.outer(Qs, Cs) + np.outer(Cs, Qs)) / q_s
            )
        else:
            t = Qs + Cs
            self.alpha = ar - a_s / (q_s + c_s) * t
            self.C = Cr + np.outer(Qs, Qs) / q_s - np.outer(t, t) / (q_s + c_s)
        self.Q = Qr - np.outer(Qs, Qs) / q_s
        self.B = np.delete(self.B, j, 0)

    def predict(self, X: Array) -> tuple[Array, Array]:
        K = self.kern(X, self.B)
        return K @ self.alpha, self.kern.amplitude + np.einsum("ij,jk,ik->i", K, self.C, K)


def health_check(gp: SparseOnlineGP, rng: np.random.Generator, lo: float, hi: float) -> None:
    """Symmetry, finiteness, Q ~ K_B^{-1}, variance range and PSD posterior at the BVs."""
    B = gp.basis_vectors
    n = gp.n_basis
    C, Q, alpha = gp.C, gp.Q, gp.alpha
    for a in (B, C, Q, alpha):
        assert np.isfinite(a).all()
    assert np.abs(C - C.T).max() <= 1e-8 * np.abs(C).max()
    assert np.abs(Q - Q.T).max() <= 1e-8 * np.abs(Q).max()
    K = gp.kernel(B, B)
    assert np.abs(Q @ K - np.eye(n)).max() <= 1e-6
    # Posterior covariance of the latent values at the BVs must be PSD: K + K C K >= 0.
    assert np.linalg.eigvalsh(K + K @ C @ K).min() >= -1e-9
    mean, var = gp.predict(rng.uniform(lo, hi, (500, gp.dim)))
    assert np.isfinite(mean).all()
    assert var.min() >= 0.0
    assert var.max() <= gp.kernel.amplitude + 1e-9


def jittered_grid(rng: np.random.Generator, dim: int, per_axis: int, spacing: float) -> Array:
    axes = [np.arange(per_axis) * spacing] * dim
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    pts = pts + rng.uniform(-0.2 * spacing, 0.2 * spacing, pts.shape)
    return pts[rng.permutation(len(pts))]


# --------------------------------------------------------------------------------------------
# kernel
# --------------------------------------------------------------------------------------------
def test_kernel_values_and_fast_path() -> None:
    rng = np.random.default_rng(0)
    kern = RBFKernel((0.5, 1.0, 2.0), amplitude=1.7)
    X = rng.normal(size=(6, 3))
    Y = rng.normal(size=(4, 3))
    ls = np.array([0.5, 1.0, 2.0])
    d2 = (((X[:, None, :] - Y[None, :, :]) / ls) ** 2).sum(-1)
    np.testing.assert_allclose(kern(X, Y), 1.7 * np.exp(-0.5 * d2), rtol=1e-13, atol=0)
    np.testing.assert_allclose(kern.k_vec(X, Y[1]), kern(X, Y[1:2])[:, 0], rtol=1e-13)
    np.testing.assert_allclose(np.diag(kern(X, X)), 1.7, rtol=0, atol=1e-15)
    assert kern.n_dims == 3
    iso = RBFKernel(0.7)
    assert iso.n_dims is None
    assert iso(X, Y).shape == (6, 4)
    assert iso(X[:, :1], Y[:, :1]).shape == (6, 4)  # a scalar length scale fits any d
    assert RBFKernel([0.5, 1.0]).length_scale == (0.5, 1.0)  # lists are normalised
    assert hash(RBFKernel((0.5, 1.0))) == hash(RBFKernel((0.5, 1.0)))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"length_scale": -1.0}, "length_scale"),
        ({"length_scale": 0.0}, "length_scale"),
        ({"length_scale": float("nan")}, "length_scale"),
        ({"length_scale": (1.0, -2.0)}, "length_scale[1]"),
        ({"length_scale": ()}, "length_scale"),
        ({"length_scale": "a"}, "length_scale"),
        ({"length_scale": 1.0, "amplitude": 0.0}, "amplitude"),
        ({"length_scale": 1.0, "amplitude": float("inf")}, "amplitude"),
    ],
)
def test_kernel_validation(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError, match=rf"^{field.replace('[', '.').replace(']', '.')}:"):
        RBFKernel(**kwargs)


def test_kernel_dimension_checks() -> None:
    kern = RBFKernel((1.0, 2.0))
    with pytest.raises(ConfigError, match=r"^X:"):
        kern(np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ConfigError, match=r"^X:"):
        kern(np.zeros((3, 2)), np.zeros((2, 3)))
    with pytest.raises(ConfigError, match=r"^x:"):
        kern.k_vec(np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(ConfigError, match=r"^x:"):
        kern.k_vec(np.zeros((3, 2)), np.zeros(3))


# --------------------------------------------------------------------------------------------
# exactness
# --------------------------------------------------------------------------------------------
def _prior(X: Array) -> Array:
    return 0.3 * X.sum(axis=1) - 1.0 + 0.2 * np.sin(2.0 * X[:, 0])


@pytest.mark.parametrize("with_prior", [False, True])
@pytest.mark.parametrize(
    ("dim", "length_scale"),
    [(1, 0.45), (2, 0.7), (3, (0.8, 1.0, 1.2))],
)
def test_matches_exact_gp_without_budget(
    dim: int, length_scale: float | tuple[float, ...], with_prior: bool
) -> None:
    rng = np.random.default_rng(10 + dim)
    if dim == 1:  # random 1-D points are too often nearly coincident: use a jittered grid
        X = jittered_grid(rng, 1, 40, 0.5)
    else:
        X = rng.uniform(0.0, 4.0 if dim == 2 else 3.0, (40, dim))
    y = np.sin(X).sum(axis=1) + 0.1 * rng.standard_normal(40)
    Xt = rng.uniform(X.min(), X.max(), (30, dim))
    kern = RBFKernel(length_scale, amplitude=1.7)
    prior = _prior if with_prior else None
    gp = SparseOnlineGP(dim, kern, noise_var=0.05, budget=None, novelty_tol=0.0, prior_mean=prior)
    added = [gp.update(x, float(t)) for x, t in zip(X, y, strict=True)]
    assert all(added) and gp.n_basis == 40 and gp.n_deletions == 0
    assert np.linalg.cond(kern(X, X)) < 1e6
    m_ref, v_ref = exact_gp(kern, X, y, Xt, 0.05, prior)
    mean, var = gp.predict_batch(Xt)
    np.testing.assert_allclose(mean, m_ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(var, v_ref, rtol=0, atol=1e-10)
    K = kern(gp.basis_vectors, gp.basis_vectors)
    assert np.abs(gp.Q @ K - np.eye(40)).max() <= 1e-7
    # Single-point paths agree with the batch path.
    for i in range(3):
        mi, vi = gp.predict(Xt[i])
        assert isinstance(mi, float) and isinstance(vi, float)
        assert mi == pytest.approx(mean[i], abs=1e-12)
        assert vi == pytest.approx(var[i], abs=1e-12)
        assert gp.mean(Xt[i]) == mi
        assert gp.variance(Xt[i]) == vi


def test_unbounded_budget_grows_past_initial_capacity() -> None:
    rng = np.random.default_rng(5)
    X = jittered_grid(rng, 2, 12, 1.0)  # 144 points > initial capacity 64
    y = np.cos(X[:, 0]) * np.sin(X[:, 1]) + 0.05 * rng.standard_normal(len(X))
    kern = RBFKernel(0.6)
    gp = SparseOnlineGP(2, kern, noise_var=0.02, budget=None, novelty_tol=0.0)
    for x, t in zip(X, y, strict=True):
        gp.update(x, float(t))
    assert gp.n_basis == len(X)
    Xt = rng.uniform(0.0, 11.0, (50, 2))
    m_ref, v_ref = exact_gp(kern, X, y, Xt, 0.02)
    mean, var = gp.predict(Xt)
    np.testing.assert_allclose(mean, m_ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(var, v_ref, rtol=0, atol=1e-10)


@pytest.mark.parametrize("amplitude", [1.0, 0.5])
def test_colocated_samples_are_projected_and_exact(amplitude: float) -> None:
    """n samples at one point: var = A w^2/(A n + w^2), mean = A sum(y)/(A n + w^2).

    With unit amplitude and w^2 = 0.1 this is the note's 0.1/(0.1 + n) = 0.0909, 0.0476,
    0.0323. The repeats have gamma = 0 < tol, so they take the projection branch (eta = 1) and
    the single-BV model is still the exact GP.
    """
    noise = 0.1
    x = np.array([0.3, -0.2])
    kern = RBFKernel(0.5, amplitude=amplitude)
    gp = SparseOnlineGP(2, kern, noise_var=noise, novelty_tol=1e-3)
    ys = [0.7, 1.1, 0.4]
    for n, y in enumerate(ys, start=1):
        added = gp.update(x, y)
        assert added == (n == 1)
        assert gp.n_basis == 1
        expected_var = amplitude * noise / (amplitude * n + noise)
        expected_mean = amplitude * sum(ys[:n]) / (amplitude * n + noise)
        assert gp.variance(x) == pytest.approx(expected_var, rel=1e-12, abs=0)
        assert gp.mean(x) == pytest.approx(expected_mean, rel=1e-12, abs=0)
        X = np.repeat(x[None], n, axis=0)
        xt = np.array([[0.3, -0.2], [0.5, 0.1], [-0.4, 0.6]])
        m_ref, v_ref = exact_gp(kern, X, np.array(ys[:n]), xt, noise)
        mean, var = gp.predict(xt)
        np.testing.assert_allclose(mean, m_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(var, v_ref, rtol=0, atol=1e-12)
    if amplitude == 1.0:
        np.testing.assert_allclose(
            [0.1 / (0.1 + n) for n in (1, 2, 3)], [0.0909, 0.0476, 0.0323], atol=5e-5
        )


def test_coincident_point_with_zero_tolerance_is_projected() -> None:
    """gamma = 0 must never be added (it would put 1/gamma into Q), even with tol = 0."""
    gp = SparseOnlineGP(1, RBFKernel(1.0), noise_var=0.1, budget=None, novelty_tol=0.0)
    assert gp.update(np.array([0.5]), 1.0)
    assert not gp.update(np.array([0.5]), 2.0)
    assert gp.n_basis == 1
    assert gp.variance(np.array([0.5])) == pytest.approx(0.1 / 2.1, rel=1e-12)
    assert np.isfinite(gp.Q).all()


# --------------------------------------------------------------------------------------------
# budgeted behaviour
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("deletion", ["score", "kl"])
@pytest.mark.parametrize(("tol", "amplitude"), [(1e-3, 1.0), (1e-2, 0.5)])
def test_fused_deletion_matches_dense_reference(
    deletion: str, tol: float, amplitude: float
) -> None:
    rng = np.random.default_rng(3)
    kern = RBFKernel((0.3, 0.4), amplitude)
    gp = SparseOnlineGP(2, kern, noise_var=0.05, budget=25, novelty_tol=tol, deletion=deletion)
    ref = DenseReferenceGP(2, kern, 0.05, 25, tol, deletion)
    X = rng.uniform(0.0, 1.5, (400, 2))
    Y = np.sin(3.0 * X[:, 0]) * np.cos(2.0 * X[:, 1]) + 0.1 * rng.standard_normal(400)
    for x, y in zip(X, Y, strict=True):
        assert gp.update(x, float(y)) == ref.update(x, float(y))
        assert gp.n_basis == len(ref.B) <= 25
        assert sorted(map(tuple, gp.basis_vectors)) == sorted(map(tuple, ref.B))
    assert gp.n_deletions > 100
    Xt = rng.uniform(0.0, 1.5, (100, 2))
    m1, v1 = gp.predict_batch(Xt)
    m2, v2 = ref.predict(Xt)
    np.testing.assert_allclose(m1, m2, rtol=0, atol=1e-8)
    np.testing.assert_allclose(v1, v2, rtol=0, atol=1e-8)


@pytest.mark.parametrize("deletion", ["score", "kl"])
def test_budget_stays_close_to_exact_gp(deletion: str) -> None:
    """300 noisy samples of a smooth 2-D function, budget 50 (deletions happen)."""
    rng = np.random.default_rng(6)
    X = rng.uniform(0.0, 2.0, (300, 2))

    def f(Z: Array) -> Array:
        return np.sin(3.0 * Z[:, 0]) + np.cos(2.0 * Z[:, 1])

    y = f(X) + 0.1 * rng.standard_normal(300)
    Xt = rng.uniform(0.2, 1.8, (200, 2))
    kern = RBFKernel(0.4)
    gp = SparseOnlineGP(2, kern, noise_var=0.01, budget=50, novelty_tol=1e-3, deletion=deletion)
    for x, t in zip(X, y, strict=True):
        gp.update(x, float(t))
        assert gp.n_basis <= 50
    assert gp.n_basis == 50 and gp.n_deletions > 50
    m_ref, v_ref = exact_gp(kern, X, y, Xt, 0.01)
    mean, var = gp.predict_batch(Xt)
    err = mean - m_ref
    assert np.abs(err).max() <= 0.25
    assert np.sqrt(np.mean(err**2)) <= 0.08
    assert np.abs(var - v_ref).max() <= 0.15


@pytest.mark.parametrize("deletion", ["score", "kl"])
def test_both_deletion_modes_respect_budget_and_stay_healthy(deletion: str) -> None:
    rng = np.random.default_rng(12345)
    gp = SparseOnlineGP(3, RBFKernel(0.3), noise_var=0.1, budget=40, deletion=deletion)
    X = rng.uniform(0.0, 1.0, (4000, 3))
    Y = rng.standard_normal(4000)
    for i, (x, y) in enumerate(zip(X, Y, strict=True)):
        gp.update(x, float(y))
        assert gp.n_basis <= 40
        if (i + 1) % 1000 == 0:
            health_check(gp, rng, 0.0, 1.0)
    assert gp.n_basis == 40
    assert gp.n_deletions > 3000
    assert gp.n_updates == 4000


def test_budget_of_one() -> None:
    rng = np.random.default_rng(1)
    gp = SparseOnlineGP(2, RBFKernel(0.2), noise_var=0.1, budget=1)
    for _ in range(200):
        gp.update(rng.uniform(0.0, 1.0, 2), float(rng.standard_normal()))
        assert gp.n_basis == 1
    health_check(gp, rng, 0.0, 1.0)


def test_numerical_health_over_100k_updates() -> None:
    """100k random updates (3-D unit cube, random targets, budget 60, ~10k deletions)."""
    rng = np.random.default_rng(12345)
    gp = SparseOnlineGP(3, RBFKernel(0.5), noise_var=0.1, budget=60, novelty_tol=1e-3)
    X = rng.uniform(0.0, 1.0, (100_000, 3))
    Y = rng.standard_normal(100_000)
    update = gp.update
    for chunk in range(4):
        for i in range(chunk * 25_000, (chunk + 1) * 25_000):
            update(X[i], Y[i])
        health_check(gp, rng, 0.0, 1.0)
    assert gp.n_basis == 60
    assert gp.n_deletions > 5000


# --------------------------------------------------------------------------------------------
# reset, persistence, API
# --------------------------------------------------------------------------------------------
def test_reset_erases_data_and_installs_prior() -> None:
    rng = np.random.default_rng(2)
    kern = RBFKernel(0.3, amplitude=0.8)
    gp = SparseOnlineGP(2, kern, budget=20)
    for _ in range(100):
        gp.update(rng.uniform(0.0, 1.0, 2), float(rng.standard_normal()))
    assert gp.n_basis == 20

    def prior(Z: Array) -> Array:
        return 5.0 - Z[:, 0]

    gp.reset(prior)
    assert gp.n_basis == 0 and gp.n_updates == 0 and gp.n_deletions == 0
    assert gp.basis_vectors.shape == (0, 2) and gp.C.shape == (0, 0) and gp.Q.shape == (0, 0)
    assert gp.prior_mean is prior
    Xt = rng.uniform(0.0, 1.0, (20, 2))
    mean, var = gp.predict_batch(Xt)
    np.testing.assert_array_equal(mean, prior(Xt))
    np.testing.assert_array_equal(var, np.full(20, 0.8))
    assert gp.mean(Xt[0]) == prior(Xt[:1])[0]
    assert gp.variance(Xt[0]) == 0.8
    # The residual is fitted: a single observation pulls the mean towards y.
    gp.update(Xt[0], 10.0)
    assert gp.mean(Xt[0]) == pytest.approx(prior(Xt[:1])[0] + 0.8 * (10.0 - 5.0 + Xt[0, 0]) / 0.9)
    gp.reset()
    assert gp.prior_mean is None and gp.mean(Xt[0]) == 0.0


def _trained(deletion: str = "score", budget: int | None = 30) -> SparseOnlineGP:
    rng = np.random.default_rng(4)
    gp = SparseOnlineGP(
        3,
        RBFKernel((0.3, 0.4, 0.5), 1.3),
        noise_var=0.07,
        budget=budget,
        novelty_tol=2e-3,
        deletion=deletion,
        prior_mean=_prior,
    )
    for _ in range(300):
        gp.update(rng.uniform(0.0, 1.0, 3), float(rng.standard_normal()))
    return gp


@pytest.mark.parametrize(("deletion", "budget"), [("score", 30), ("kl", 30), ("score", None)])
def test_state_dict_round_trip_is_bit_exact(deletion: str, budget: int | None) -> None:
    gp = _trained(deletion, budget)
    state = gp.state_dict()
    other = SparseOnlineGP(1, RBFKernel(1.0), prior_mean=_prior)  # different config
    other.load_state_dict(state)
    assert other.n_basis == gp.n_basis and other.kernel == gp.kernel
    assert (other.budget, other.deletion, other.noise_var) == (budget, deletion, 0.07)
    Xt = np.random.default_rng(9).uniform(0.0, 1.0, (50, 3))
    for a, b in zip(gp.predict_batch(Xt), other.predict_batch(Xt), strict=True):
        assert np.array_equal(a, b)
    assert gp.predict(Xt[0]) == other.predict(Xt[0])
    # Further updates stay bit-for-bit identical.
    rng = np.random.default_rng(11)
    for _ in range(100):
        x, y = rng.uniform(0.0, 1.0, 3), float(rng.standard_normal())
        assert gp.update(x, y) == other.update(x, y)
    for a, b in zip(gp.predict_batch(Xt), other.predict_batch(Xt), strict=True):
        assert np.array_equal(a, b)
    assert np.array_equal(gp.C, other.C) and np.array_equal(gp.Q, other.Q)
    assert (gp.n_updates, gp.n_deletions) == (other.n_updates, other.n_deletions)


def test_state_dict_survives_npz_and_json(tmp_path: Path) -> None:
    gp = _trained()
    state = gp.state_dict()
    Xt = np.random.default_rng(9).uniform(0.0, 1.0, (20, 3))
    want = gp.predict_batch(Xt)

    np.savez(tmp_path / "gp.npz", **state)
    with np.load(tmp_path / "gp.npz", allow_pickle=False) as z:
        loaded = {k: z[k] for k in z.files}
    a = SparseOnlineGP(3, RBFKernel(1.0), prior_mean=_prior)
    a.load_state_dict(loaded)
    assert all(np.array_equal(u, v) for u, v in zip(a.predict_batch(Xt), want, strict=True))

    text = json.dumps({k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in state.items()})
    b = SparseOnlineGP(3, RBFKernel(1.0), prior_mean=_prior)
    b.load_state_dict(json.loads(text))
    assert all(np.array_equal(u, v) for u, v in zip(b.predict_batch(Xt), want, strict=True))

    empty = SparseOnlineGP(2, RBFKernel(0.5))
    c = SparseOnlineGP(2, RBFKernel(0.5))
    c.load_state_dict(
        json.loads(
            json.dumps(
                {
                    k: v.tolist() if isinstance(v, np.ndarray) else v
                    for k, v in empty.state_dict().items()
                }
            )
        )
    )
    assert c.n_basis == 0 and c.variance(np.zeros(2)) == 1.0


def test_load_state_dict_rejects_bad_state_and_keeps_gp() -> None:
    gp = _trained()
    good = gp.state_dict()
    target = SparseOnlineGP(3, RBFKernel(1.0))
    bad_cases: list[tuple[dict[str, Any], str]] = [
        ({k: v for k, v in good.items() if k != "alpha"}, "state_dict"),
        ({**good, "format": "other"}, r"state_dict\['format'\]"),
        ({**good, "alpha": np.zeros(3)}, r"state_dict\['alpha'\]"),
        ({**good, "C": np.asarray(good["C"]) + np.triu(np.ones_like(good["C"]), 1)}, "symmetric"),
        ({**good, "Q": np.full_like(good["Q"], np.nan)}, r"state_dict\['Q'\]"),
        ({**good, "noise_var": -1.0}, "noise_var"),
        ({**good, "budget": 5}, "exceed budget"),
    ]
    for state, pattern in bad_cases:
        with pytest.raises(ConfigError, match=pattern):
            target.load_state_dict(state)
        assert target.n_basis == 0 and target.dim == 3 and target.kernel == RBFKernel(1.0)


def test_properties_are_copies() -> None:
    gp = _trained()
    a = gp.alpha
    a[:] = 0.0
    c = gp.C
    c[:] = 0.0
    b = gp.basis_vectors
    b[:] = 0.0
    assert not np.array_equal(gp.alpha, a)
    assert not np.array_equal(gp.C, c)
    assert not np.array_equal(gp.basis_vectors, b)
    assert "SparseOnlineGP(dim=3" in repr(gp)


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"dim": 0}, "dim"),
        ({"dim": 1.5}, "dim"),
        ({"dim": 3, "kernel": RBFKernel((1.0, 1.0))}, "kernel"),
        ({"kernel": "rbf"}, "kernel"),
        ({"noise_var": 0.0}, "noise_var"),
        ({"noise_var": float("nan")}, "noise_var"),
        ({"budget": 0}, "budget"),
        ({"budget": 2.5}, "budget"),
        ({"novelty_tol": -1e-3}, "novelty_tol"),
        ({"novelty_tol": float("inf")}, "novelty_tol"),
        ({"deletion": "oldest"}, "deletion"),
        ({"prior_mean": 3.0}, "prior_mean"),
    ],
)
def test_constructor_validation(kwargs: dict[str, Any], field: str) -> None:
    args: dict[str, Any] = {"dim": 2, "kernel": RBFKernel(1.0), **kwargs}
    with pytest.raises(ConfigError, match=rf"^{field}:"):
        SparseOnlineGP(**args)


def test_call_validation() -> None:
    gp = SparseOnlineGP(2, RBFKernel(1.0))
    assert issubclass(ConfigError, ValueError)
    with pytest.raises(ConfigError, match=r"^x:"):
        gp.update(np.zeros(3), 1.0)
    with pytest.raises(ConfigError, match=r"^x:"):
        gp.update(np.array([0.0, np.nan]), 1.0)
    with pytest.raises(ConfigError, match=r"^y:"):
        gp.update(np.zeros(2), float("inf"))
    with pytest.raises(ConfigError, match=r"^y:"):
        gp.update(np.zeros(2), "1")
    with pytest.raises(ConfigError, match=r"^x:"):
        gp.predict(np.zeros((4, 3)))
    with pytest.raises(ConfigError, match=r"^x:"):
        gp.variance(np.zeros(1))
    with pytest.raises(ConfigError, match=r"^x:"):
        gp.mean(np.array([np.inf, 0.0]))
    with pytest.raises(ConfigError, match=r"^prior_mean:"):
        gp.reset(prior_mean="zero")
    assert gp.n_updates == 0  # rejected calls change nothing

    bad = SparseOnlineGP(2, RBFKernel(1.0), prior_mean=lambda Z: np.full(len(Z), np.nan))
    with pytest.raises(ConfigError, match=r"^prior_mean:"):
        bad.update(np.zeros(2), 1.0)
    wrong = SparseOnlineGP(2, RBFKernel(1.0), prior_mean=lambda Z: np.zeros(3))
    with pytest.raises(ConfigError, match=r"^prior_mean:"):
        wrong.predict(np.zeros((2, 2)))
