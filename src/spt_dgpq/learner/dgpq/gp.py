"""Sparse online Gaussian-process regression (Csató & Opper 2002) with a budgeted basis set.

One :class:`SparseOnlineGP` is kept per action by the DGPQ learner. It regresses residuals
``y - prior_mean(x)`` with a zero-mean GP whose posterior is parametrised by a set of basis
vectors (BVs) ``B = {b_1..b_n}``, a vector ``alpha`` (n,) and a matrix ``C`` (n, n)::

    mean(x)     = prior_mean(x) + k_B(x)^T alpha
    variance(x) = k(x, x) + k_B(x)^T C k_B(x)          (latent variance, no noise term)

together with ``Q = K_B^{-1}`` (n, n), the inverse Gram matrix of the BVs, which is maintained
by rank-one updates and used for the novelty test and for deletions. The equations are those
of Csató & Opper, "Sparse on-line Gaussian processes", Neural Computation 14 (2002), as
transcribed in section 2 of the project's DGPQ research notes (``research-dgpq.md``).

Every update costs O(n^2) time; no O(n^3) operation is ever performed.

Implementation notes (performance and numerics):

* C and Q live as C-contiguous (n, n) blocks at the start of preallocated flat buffers
  (capacity ``budget + 1``, or doubling when unbounded). Growing the BV set re-lays the block
  into a second buffer in the same pass that applies the rank-one update; at the budget the
  "add x, then delete one BV" step is fused into one in-place rank-3 update of C and rank-2
  update of Q, so the steady state never moves data.
* Matrix-vector products use :func:`numpy.einsum`, not BLAS: OpenBLAS starts threads even for
  tiny level-2 calls, which is slower here and degrades badly on a loaded machine.
* Every update to C and Q is a sum of terms ``l_i * r_j`` with ``r = +-l``, so both matrices
  stay exactly (bitwise) symmetric; this replaces the explicit "symmetrise C and Q" step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Literal, TypeAlias

import numpy as np
import numpy.typing as npt

from spt_dgpq._checks import FloatArray, finite_real, integer, positive_real
from spt_dgpq._errors import ConfigError

__all__ = ["PriorMean", "RBFKernel", "SparseOnlineGP", "StateDict"]

PriorMean: TypeAlias = Callable[[FloatArray], npt.ArrayLike]
"""A prior mean: maps a batch of points (n, d) to their prior means (n,)."""
StateDict: TypeAlias = dict[str, FloatArray | float | int | str | None]
"""The serialisable state of a :class:`SparseOnlineGP` (arrays and scalars only)."""

_FORMAT = "spt_dgpq.SparseOnlineGP/1"
# Hard floor on the novelty gamma, relative to k(x, x). A point whose gamma is below the floor
# is always projected (never added), even with novelty_tol = 0: adding it would put 1/gamma
# (huge, or infinite) into Q = K_B^{-1}.
_GAMMA_FLOOR = 1e-10
_TINY = 1e-300
_SQRT_HALF = math.sqrt(0.5)
_INITIAL_CAPACITY = 64


def _sq_dists(a: FloatArray, b: FloatArray) -> FloatArray:
    """Pairwise squared Euclidean distances between rows of a (n, d) and b (m, d) -> (n, m).

    Loops over the (small) dimension so that memory stays O(n m), and uses differences rather
    than the |a|^2 + |b|^2 - 2 a.b expansion, which loses accuracy for close points.
    """
    out: FloatArray = np.subtract.outer(a[:, 0], b[:, 0])
    out *= out
    for i in range(1, a.shape[1]):
        t = np.subtract.outer(a[:, i], b[:, i])
        t *= t
        out += t
    return out


# --------------------------------------------------------------------------------------------
# kernel
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RBFKernel:
    """Squared-exponential kernel ``k(x, y) = amplitude * exp(-0.5 * sum_i ((x_i - y_i)/l_i)^2)``.

    Attributes:
        length_scale: One positive length scale for all input dimensions, or one per dimension
            (a tuple of length d), in the units of the inputs.
        amplitude: Signal variance, ``k(x, x) = amplitude`` (> 0).

    Raises:
        ConfigError: If a length scale or the amplitude is not finite and positive.
    """

    length_scale: float | tuple[float, ...]
    amplitude: float = 1.0
    _inv_scaled: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        fix_ls = "pass positive, finite length scales"
        ls: object = self.length_scale
        if isinstance(ls, tuple | list | np.ndarray):
            vals = tuple(
                positive_real(v, f"length_scale[{i}]", fix_ls)
                for i, v in enumerate(np.asarray(ls, dtype=object).reshape(-1))
            )
            if not vals:
                raise ConfigError(
                    "length_scale: must not be empty (got ()); pass a float or one value per dim"
                )
            object.__setattr__(self, "length_scale", vals)
            inv = np.asarray(vals, dtype=np.float64)
        else:
            v = positive_real(ls, "length_scale", "pass a positive length scale")
            object.__setattr__(self, "length_scale", v)
            inv = np.asarray([v], dtype=np.float64)
        amp = positive_real(self.amplitude, "amplitude", "pass a positive signal variance")
        object.__setattr__(self, "amplitude", amp)
        # sqrt(0.5)/l, so that k = amplitude * exp(-|x*s - y*s|^2).
        object.__setattr__(self, "_inv_scaled", _SQRT_HALF / inv)

    @property
    def n_dims(self) -> int | None:
        """Number of input dimensions fixed by per-dimension length scales, else None."""
        return len(self.length_scale) if isinstance(self.length_scale, tuple) else None

    def input_scale(self, dim: int, name: str = "X") -> FloatArray:
        """Per-dimension factors ``sqrt(0.5)/length_scale`` broadcast to shape (dim,).

        Args:
            dim: Input dimension d.
            name: Argument name used in the error message.

        Returns:
            A new array of shape (dim,) such that ``k(x, y) = amplitude * exp(-|s*x - s*y|^2)``.

        Raises:
            ConfigError: If per-dimension length scales do not have ``dim`` entries.
        """
        nd = self.n_dims
        if nd is None:
            return np.full(dim, self._inv_scaled[0], dtype=np.float64)
        if nd != dim:
            raise ConfigError(
                f"{name}: has {dim} columns but the kernel has {nd} per-dimension length "
                f"scales; pass inputs with {nd} columns or a matching length_scale"
            )
        return self._inv_scaled.copy()

    def __call__(self, X: npt.ArrayLike, Y: npt.ArrayLike) -> FloatArray:
        """Gram matrix between two batches of points.

        Args:
            X: Points, shape (n, d).
            Y: Points, shape (m, d).

        Returns:
            ``K[i, j] = k(X[i], Y[j])``, shape (n, m), float64.

        Raises:
            ConfigError: If X or Y is not 2-D, their widths differ, or do not match the
                per-dimension length scales.
        """
        xa = np.asarray(X, dtype=np.float64)
        ya = np.asarray(Y, dtype=np.float64)
        if xa.ndim != 2 or ya.ndim != 2 or xa.shape[1] != ya.shape[1] or xa.shape[1] == 0:
            raise ConfigError(
                f"X: expected arrays of shape (n, d) and (m, d) with d >= 1 "
                f"(got {xa.shape} and {ya.shape}); pass 2-D arrays with equal widths"
            )
        s = self.input_scale(xa.shape[1], "X")
        k = np.exp(-_sq_dists(xa * s, ya * s))
        if self.amplitude != 1.0:
            k *= self.amplitude
        return k

    def k_vec(self, B: npt.ArrayLike, x: npt.ArrayLike) -> FloatArray:
        """Kernel between a batch of points and one point (fast path).

        Args:
            B: Points, shape (n, d).
            x: One point, shape (d,).

        Returns:
            ``k[i] = k(B[i], x)``, shape (n,), float64.

        Raises:
            ConfigError: If the shapes are inconsistent.
        """
        ba = np.asarray(B, dtype=np.float64)
        xa = np.asarray(x, dtype=np.float64)
        if ba.ndim != 2 or xa.shape != (ba.shape[1],) or xa.shape[0] == 0:
            raise ConfigError(
                f"x: expected B of shape (n, d) and x of shape (d,) with d >= 1 "
                f"(got {ba.shape} and {xa.shape}); pass a matching point"
            )
        s = self.input_scale(xa.shape[0], "x")
        diff = ba * s - xa * s
        k: FloatArray = np.exp(-np.einsum("ij,ij->i", diff, diff))
        if self.amplitude != 1.0:
            k *= self.amplitude
        return k


# --------------------------------------------------------------------------------------------
# sparse online GP
# --------------------------------------------------------------------------------------------
class SparseOnlineGP:
    """Budgeted sparse online GP regression (Csató & Opper 2002) on residuals of a prior mean.

    Each :meth:`update` performs one exact Gaussian-likelihood step (section 2.2 of the note):
    if the new point is novel (its RKHS projection residual ``gamma >= novelty_tol *
    amplitude``) it becomes a basis vector, otherwise the update is projected onto the existing
    BVs (with Csató's ``eta = 1/(1 + gamma r)`` factor). When the BV count would exceed
    ``budget`` the BV with the smallest score (the new point included) is deleted (section 2.3).

    With ``budget=None`` and ``novelty_tol=0`` the model equals the exact GP posterior with
    Gaussian noise ``noise_var`` (up to rounding), as long as no two inputs (nearly) coincide.

    The order of the basis vectors is not chronological: a deletion puts the newest BV into the
    freed slot.

    Args:
        dim: Input dimension d (>= 1).
        kernel: Covariance function; ``kernel.amplitude`` is the prior variance k(x, x).
        noise_var: Observation noise variance omega^2 (> 0), in squared target units.
        budget: Maximum number of basis vectors (>= 1), or None for unlimited.
        novelty_tol: Novelty threshold relative to k(x, x) (>= 0). A point is added as a BV iff
            ``gamma >= novelty_tol * amplitude`` and gamma exceeds a hard floor of
            ``1e-10 * amplitude``. 1e-3 to 1e-2 keeps K_B well conditioned.
        deletion: ``"score"``: delete argmin ``|alpha_i| / Q_ii`` with the projection downdate
            (C-O eq. 25); ``"kl"``: delete argmin ``alpha_i^2 / (Q_ii + C_ii)`` with the
            KL-optimal downdate.
        prior_mean: Callable mapping points (n, d) to prior means (n,); None for a zero prior.

    Raises:
        ConfigError: On any invalid argument.
    """

    def __init__(
        self,
        dim: int,
        kernel: RBFKernel,
        noise_var: float = 0.1,
        budget: int | None = 200,
        novelty_tol: float = 1e-3,
        deletion: Literal["score", "kl"] = "score",
        prior_mean: PriorMean | None = None,
    ) -> None:
        self._configure(dim, kernel, noise_var, budget, novelty_tol, deletion)
        self._prior = self._check_prior(prior_mean)
        self._allocate(_INITIAL_CAPACITY if self._budget is None else self._budget + 1)
        self._n_updates = 0
        self._n_deletions = 0

    # ---------------------------------------------------------------- configuration
    def _configure(
        self,
        dim: object,
        kernel: object,
        noise_var: object,
        budget: object,
        novelty_tol: object,
        deletion: object,
    ) -> None:
        d = integer(dim, "dim", 1, "pass the input dimension as an int >= 1")
        if not isinstance(kernel, RBFKernel):
            raise ConfigError(
                f"kernel: must be an RBFKernel (got {type(kernel).__name__}); pass RBFKernel(...)"
            )
        nd = kernel.n_dims
        if nd is not None and nd != d:
            raise ConfigError(
                f"kernel: has {nd} per-dimension length scales but dim={d}; pass a float "
                f"length_scale or one with {d} entries"
            )
        scale = kernel.input_scale(d, "kernel")
        noise = positive_real(noise_var, "noise_var", "pass a positive noise variance")
        b: int | None
        if budget is None:
            b = None
        else:
            b = integer(budget, "budget", 1, "pass an int >= 1 (e.g. 200), or None for no budget")
        tol = finite_real(novelty_tol, "novelty_tol", "pass a finite value >= 0, e.g. 1e-3")
        if tol < 0.0:
            raise ConfigError(f"novelty_tol: must be >= 0 (got {tol!r}); pass e.g. 1e-3")
        if deletion not in ("score", "kl"):
            raise ConfigError(f"deletion: must be 'score' or 'kl' (got {deletion!r})")
        self._dim = d
        self._shape = (d,)
        self._kernel = kernel
        self._scale = scale
        self._amp = kernel.amplitude
        self._noise = noise
        self._budget = b
        self._tol = tol
        self._tol_abs = max(tol, _GAMMA_FLOOR) * kernel.amplitude
        self._deletion: Literal["score", "kl"] = "kl" if deletion == "kl" else "score"

    @staticmethod
    def _check_prior(prior_mean: object) -> PriorMean | None:
        if prior_mean is not None and not callable(prior_mean):
            raise ConfigError(
                f"prior_mean: must be callable or None (got {type(prior_mean).__name__}); "
                "pass a function mapping (n, d) points to (n,) means"
            )
        return prior_mean

    # ---------------------------------------------------------------- storage
    def _allocate(self, cap: int) -> None:
        """Allocate empty storage for ``cap`` basis vectors and set n = 0."""
        self._cap = cap
        d = self._dim
        self._B: FloatArray = np.zeros((cap, d))
        self._Bs: FloatArray = np.zeros((cap, d))  # B * sqrt(0.5)/length_scale
        self._alpha: FloatArray = np.zeros(cap)
        # Two flat buffers per matrix; the current (n, n) block is a prefix of buffer _cur.
        self._cbuf: tuple[FloatArray, FloatArray] = (np.zeros(cap * cap), np.zeros(cap * cap))
        self._qbuf: tuple[FloatArray, FloatArray] = (np.zeros(cap * cap), np.zeros(cap * cap))
        self._ws: FloatArray = np.zeros(cap * cap)  # scratch for outer products
        self._L: FloatArray = np.zeros((3, cap))  # scratch for rank-k factors
        self._R: FloatArray = np.zeros((3, cap))
        self._cur = 0
        self._set_size(0)

    def _set_size(self, n: int) -> None:
        """Set n and refresh the (n, n) views C and Q into the current buffers."""
        self._n = n
        self._C: FloatArray = self._cbuf[self._cur][: n * n].reshape(n, n)
        self._Q: FloatArray = self._qbuf[self._cur][: n * n].reshape(n, n)

    def _grow(self) -> None:
        """Double the capacity (only when budget is None), keeping all data."""
        n = self._n
        B, Bs, alpha, C, Q = self._B, self._Bs, self._alpha, self._C, self._Q
        self._allocate(2 * self._cap)
        self._B[:n] = B[:n]
        self._Bs[:n] = Bs[:n]
        self._alpha[:n] = alpha[:n]
        self._cbuf[0][: n * n] = C.reshape(-1)
        self._qbuf[0][: n * n] = Q.reshape(-1)
        self._set_size(n)

    def _scratch(self, n: int) -> FloatArray:
        return self._ws[: n * n].reshape(n, n)

    # ---------------------------------------------------------------- read-only properties
    @property
    def dim(self) -> int:
        """Input dimension d."""
        return self._dim

    @property
    def kernel(self) -> RBFKernel:
        """The covariance function."""
        return self._kernel

    @property
    def noise_var(self) -> float:
        """Observation noise variance omega^2."""
        return self._noise

    @property
    def budget(self) -> int | None:
        """Maximum number of basis vectors (None = unlimited)."""
        return self._budget

    @property
    def novelty_tol(self) -> float:
        """Novelty threshold relative to k(x, x)."""
        return self._tol

    @property
    def deletion(self) -> Literal["score", "kl"]:
        """Deletion rule, ``"score"`` or ``"kl"``."""
        return self._deletion

    @property
    def prior_mean(self) -> PriorMean | None:
        """The current prior-mean callable (None = zero prior)."""
        return self._prior

    @property
    def n_basis(self) -> int:
        """Current number of basis vectors n."""
        return self._n

    @property
    def n_updates(self) -> int:
        """Number of :meth:`update` calls since construction or the last :meth:`reset`."""
        return self._n_updates

    @property
    def n_deletions(self) -> int:
        """Number of BV deletions since construction or the last :meth:`reset`."""
        return self._n_deletions

    @property
    def basis_vectors(self) -> FloatArray:
        """Copy of the basis vectors, shape (n, d)."""
        return self._B[: self._n].copy()

    @property
    def alpha(self) -> FloatArray:
        """Copy of alpha, shape (n,)."""
        return self._alpha[: self._n].copy()

    @property
    def C(self) -> FloatArray:
        """Copy of C (negative semi-definite), shape (n, n)."""
        return self._C.copy()

    @property
    def Q(self) -> FloatArray:
        """Copy of Q = K_B^{-1} (as tracked by rank-one updates), shape (n, n)."""
        return self._Q.copy()

    def __repr__(self) -> str:
        return (
            f"SparseOnlineGP(dim={self._dim}, kernel={self._kernel!r}, noise_var={self._noise!r}, "
            f"budget={self._budget!r}, novelty_tol={self._tol!r}, deletion={self._deletion!r}, "
            f"n_basis={self._n})"
        )

    # ---------------------------------------------------------------- input helpers
    def _point(self, x: npt.ArrayLike) -> FloatArray:
        xv = np.asarray(x, dtype=np.float64)
        if xv.shape != self._shape:
            raise ConfigError(
                f"x: expected shape ({self._dim},) (got {xv.shape}); pass one {self._dim}-D point"
            )
        if not np.isfinite(xv).all():
            raise ConfigError(f"x: must be finite (got {xv.tolist()}); remove NaN/inf inputs")
        return xv

    def _points(self, X: npt.ArrayLike) -> FloatArray:
        xa = np.asarray(X, dtype=np.float64)
        if xa.ndim != 2 or xa.shape[1] != self._dim:
            raise ConfigError(
                f"x: expected shape (m, {self._dim}) (got {xa.shape}); pass a batch of "
                f"{self._dim}-D points"
            )
        if not np.isfinite(xa).all():
            raise ConfigError("x: must be finite (got NaN/inf entries); remove NaN/inf inputs")
        return xa

    def _prior_point(self, xv: FloatArray) -> float:
        if self._prior is None:
            return 0.0
        out = np.asarray(self._prior(xv[None, :]), dtype=np.float64)
        if out.size != 1:
            raise ConfigError(
                f"prior_mean: returned shape {out.shape} for one point; return shape (1,)"
            )
        mu = float(out.reshape(-1)[0])
        if not math.isfinite(mu):
            raise ConfigError(
                f"prior_mean: returned a non-finite value ({mu}); return finite means"
            )
        return mu

    def _prior_points(self, xa: FloatArray) -> FloatArray:
        if self._prior is None:
            return np.zeros(xa.shape[0])
        out = np.array(self._prior(xa), dtype=np.float64).reshape(-1)
        if out.shape != (xa.shape[0],):
            raise ConfigError(
                f"prior_mean: returned {out.size} values for {xa.shape[0]} points; "
                "return shape (n,)"
            )
        if not np.isfinite(out).all():
            raise ConfigError("prior_mean: returned non-finite values; return finite means")
        return out

    def _k_point(self, xv: FloatArray) -> FloatArray:
        """k_B(x) for a validated point x (d,), shape (n,); requires n > 0."""
        diff = self._Bs[: self._n] - xv * self._scale
        k: FloatArray = np.exp(-np.einsum("ij,ij->i", diff, diff))
        if self._amp != 1.0:
            k *= self._amp
        return k

    # ---------------------------------------------------------------- prediction
    def mean(self, x: npt.ArrayLike) -> float:
        """Posterior mean at one point.

        Args:
            x: One point, shape (d,).

        Returns:
            ``prior_mean(x) + k_B(x)^T alpha``, in target units.
        """
        xv = self._point(x)
        mu = self._prior_point(xv)
        if self._n == 0:
            return mu
        return mu + float(self._k_point(xv) @ self._alpha[: self._n])

    def variance(self, x: npt.ArrayLike) -> float:
        """Latent posterior variance at one point (no noise), clamped at >= 0.

        Args:
            x: One point, shape (d,).

        Returns:
            ``k(x, x) + k_B(x)^T C k_B(x)``, in squared target units, in [0, amplitude].
        """
        return self._variance(self._point(x))

    def _variance(self, xv: FloatArray) -> float:
        """:meth:`variance` of a validated float64 point (the learner's hot path)."""
        if self._n == 0:
            return self._amp
        k = self._k_point(xv)
        v = self._amp + float(k @ np.einsum("ij,j->i", self._C, k))
        return v if v > 0.0 else 0.0

    def predict_point(self, x: npt.ArrayLike) -> tuple[float, float]:
        """Posterior mean and latent variance at one point (one kernel evaluation).

        Args:
            x: One point, shape (d,).

        Returns:
            ``(mean, variance)`` as floats.
        """
        return self._predict_point(self._point(x))

    def _predict_point(self, xv: FloatArray) -> tuple[float, float]:
        """:meth:`predict_point` of a validated float64 point (the learner's hot path)."""
        mu = self._prior_point(xv)
        n = self._n
        if n == 0:
            return mu, self._amp
        k = self._k_point(xv)
        v = self._amp + float(k @ np.einsum("ij,j->i", self._C, k))
        return mu + float(k @ self._alpha[:n]), (v if v > 0.0 else 0.0)

    def predict_batch(self, X: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Posterior means and latent variances at a batch of points.

        Args:
            X: Points, shape (m, d).

        Returns:
            ``(mean, variance)``, each of shape (m,); variances clamped at >= 0.
        """
        xa = self._points(X)
        mu = self._prior_points(xa)
        n = self._n
        if n == 0:
            return mu, np.full(xa.shape[0], self._amp)
        K = np.exp(-_sq_dists(xa * self._scale, self._Bs[:n]))
        if self._amp != 1.0:
            K *= self._amp
        mean: FloatArray = mu + K @ self._alpha[:n]
        var: FloatArray = self._amp + np.einsum("ij,ij->i", K @ self._C, K)
        np.maximum(var, 0.0, out=var)
        return mean, var

    def predict(self, x: npt.ArrayLike) -> tuple[float, float] | tuple[FloatArray, FloatArray]:
        """Posterior mean and latent variance (no noise).

        Args:
            x: One point (d,) or a batch (m, d).

        Returns:
            For one point, ``(mean, variance)`` as floats; for a batch, two arrays of shape
            (m,). Mean is ``prior_mean(x) + k_B(x)^T alpha``; variance is
            ``k(x, x) + k_B(x)^T C k_B(x)`` clamped at >= 0.
        """
        if np.ndim(x) == 1:
            return self.predict_point(x)
        return self.predict_batch(x)

    # ---------------------------------------------------------------- learning
    def update(self, x: npt.ArrayLike, y: float) -> bool:
        """Condition on one noisy observation ``y = f(x) + noise``.

        The residual ``y - prior_mean(x)`` is absorbed (section 2.2 of the note); if the BV
        count would then exceed the budget, one BV is deleted (section 2.3). Cost O(n^2).

        Args:
            x: Input point, shape (d,).
            y: Observed target (finite), in target units.

        Returns:
            True if x was novel and added as a basis vector (it may have been deleted again at
            once if it had the lowest score), False if the update was projected onto the
            existing basis.

        Raises:
            ConfigError: If x has the wrong shape, or x, y or the prior mean are not finite.
        """
        xv = self._point(x)
        yv = finite_real(y, "y", "pass a finite float target; remove NaN/inf targets")
        return self._update(xv, yv)

    def _update(self, xv: FloatArray, yv: float) -> bool:
        """:meth:`update` with a validated float64 point and finite target (hot path)."""
        resid = yv - self._prior_point(xv)
        self._n_updates += 1
        amp = self._amp
        noise = self._noise
        xs = xv * self._scale
        n = self._n
        if n == 0:
            denom = amp + noise
            self._B[0] = xv
            self._Bs[0] = xs
            self._alpha[0] = resid / denom
            self._set_size(1)
            self._C[0, 0] = -1.0 / denom
            self._Q[0, 0] = 1.0 / amp
            return True

        diff = self._Bs[:n] - xs
        k = np.exp(-np.einsum("ij,ij->i", diff, diff))
        if amp != 1.0:
            k *= amp
        c = np.einsum("ij,j->i", self._C, k)  # C k
        e = np.einsum("ij,j->i", self._Q, k)  # e_hat = Q k
        sig2 = amp + float(k @ c)
        if sig2 < 0.0:
            sig2 = 0.0
        gamma = amp - float(k @ e)
        if gamma < 0.0:
            gamma = 0.0
        denom = sig2 + noise
        alpha = self._alpha[:n]
        q = (resid - float(k @ alpha)) / denom
        r = -1.0 / denom

        if gamma < self._tol_abs:
            # Not novel: alpha += q eta s, C += r eta s s^T with s = C k + e_hat.
            s = c + e
            # 1 + gamma r = (sig2 + noise - gamma)/denom >= noise/denom whenever sig2 >= gamma.
            eta = 1.0 / max(1.0 + gamma * r, noise / denom)
            alpha += (q * eta) * s
            u = s * math.sqrt(eta / denom)
            ws = self._scratch(n)
            np.einsum("i,j->ij", u, -u, out=ws)
            self._C += ws
            return False
        if self._budget is not None and n >= self._budget:
            self._add_and_delete(xv, xs, c, e, q, r, gamma)
        else:
            self._add(xv, xs, c, e, q, r, gamma)
        return True

    def _add(
        self,
        xv: FloatArray,
        xs: FloatArray,
        c: FloatArray,
        e: FloatArray,
        q: float,
        r: float,
        gamma: float,
    ) -> None:
        """Append x as BV number n (no deletion): section 2.2, "add x to BV"."""
        if self._n == self._cap:
            self._grow()
        n = self._n
        n1 = n + 1
        other = 1 - self._cur
        new_c = self._cbuf[other][: n1 * n1].reshape(n1, n1)
        new_q = self._qbuf[other][: n1 * n1].reshape(n1, n1)
        ws = self._scratch(n)
        # C <- [[C + r c c^T, r c], [r c^T, r]]
        u = c * math.sqrt(-r)
        np.einsum("i,j->ij", u, -u, out=ws)
        np.add(self._C, ws, out=new_c[:n, :n])
        rc = r * c
        new_c[n, :n] = rc
        new_c[:n, n] = rc
        new_c[n, n] = r
        # Q <- [[Q + e e^T / gamma, -e / gamma], [-e^T / gamma, 1 / gamma]]
        inv_g = 1.0 / gamma
        w = e * math.sqrt(inv_g)
        np.einsum("i,j->ij", w, w, out=ws)
        np.add(self._Q, ws, out=new_q[:n, :n])
        ve = -inv_g * e
        new_q[n, :n] = ve
        new_q[:n, n] = ve
        new_q[n, n] = inv_g
        self._alpha[:n] += q * c
        self._alpha[n] = q
        self._B[n] = xv
        self._Bs[n] = xs
        self._cur = other
        self._set_size(n1)

    def _add_and_delete(
        self,
        xv: FloatArray,
        xs: FloatArray,
        c: FloatArray,
        e: FloatArray,
        q: float,
        r: float,
        gamma: float,
    ) -> None:
        """Add x (making n+1 BVs) and delete the lowest-scoring BV, fused and in place.

        Equivalent to the "add" step followed by the section-2.3 deletion on the (n+1)-BV
        model, but the (n+1) x (n+1) matrices are never formed: the scores and the deleted
        BV's column are computed in O(n), the new BV takes the deleted BV's slot, and C and Q
        get one symmetric low-rank update each.
        """
        inv_g = 1.0 / gamma
        j, a_s, c_s, q_s = self._deletion_choice(c, e, q, r, inv_g)
        cs, qs = self._take_slot(j, xv, xs, c, e, q, r, inv_g)
        self._downdate(c, e, r, inv_g, cs, qs, a_s, c_s, q_s)
        self._n_deletions += 1

    def _deletion_choice(
        self, c: FloatArray, e: FloatArray, q: float, r: float, inv_g: float
    ) -> tuple[int, float, float, float]:
        """The BV to delete from the (n+1)-BV model: its index j, alpha_j, C_jj and Q_jj."""
        n = self._n
        # Diagonals of C, Q and alpha of the (n+1)-BV model.
        d_c = np.empty(n + 1)
        d_q = np.empty(n + 1)
        a_p = np.empty(n + 1)
        d_c[:n] = self._C.diagonal() + r * (c * c)
        d_c[n] = r
        d_q[:n] = self._Q.diagonal() + inv_g * (e * e)
        d_q[n] = inv_g
        a_p[:n] = self._alpha[:n] + q * c
        a_p[n] = q
        if self._deletion == "score":
            scores = np.abs(a_p) / np.maximum(d_q, _TINY)
        else:
            scores = a_p * a_p / np.maximum(d_q + d_c, _TINY)
        j = int(np.argmin(scores))
        return j, float(a_p[j]), float(d_c[j]), max(float(d_q[j]), _TINY)

    def _take_slot(
        self,
        j: int,
        xv: FloatArray,
        xs: FloatArray,
        c: FloatArray,
        e: FloatArray,
        q: float,
        r: float,
        inv_g: float,
    ) -> tuple[FloatArray, FloatArray]:
        """Apply the add step to alpha, put the new BV in slot j; return column j of C and Q.

        The columns are those of the (n+1)-BV model, in the order after the new BV took slot
        j. For ``j < n``, ``c[j]`` and ``e[j]`` are zeroed, so that the add-step rank-one
        terms of :meth:`_downdate` do not touch row/column j.
        """
        n = self._n
        C = self._C
        Q = self._Q
        alpha = self._alpha[:n]
        if j == n:
            # The new point itself is deleted: its cross terms are r c and -e / gamma.
            cs = r * c
            qs = -inv_g * e
            alpha += q * c
            return cs, qs
        # Column j of the (n+1)-BV C and Q, in the order after the new BV takes slot j.
        cj = float(c[j])
        ej = float(e[j])
        cs = C[:, j] + (r * cj) * c
        cs[j] = r * cj
        qs = Q[:, j] + (inv_g * ej) * e
        qs[j] = -inv_g * ej
        # Put the new BV in slot j: its row/column are final apart from the downdate.
        rc = r * c
        C[j, :] = rc
        C[:, j] = rc
        C[j, j] = r
        ve = -inv_g * e
        Q[j, :] = ve
        Q[:, j] = ve
        Q[j, j] = inv_g
        c[j] = 0.0  # the add-step rank-one terms must not touch row/column j
        e[j] = 0.0
        alpha += q * c
        alpha[j] = q
        self._B[j] = xv
        self._Bs[j] = xs
        return cs, qs

    def _downdate(
        self,
        c: FloatArray,
        e: FloatArray,
        r: float,
        inv_g: float,
        cs: FloatArray,
        qs: FloatArray,
        a_s: float,
        c_s: float,
        q_s: float,
    ) -> None:
        """Delete the BV of column ``cs``/``qs``: the add-step terms plus the downdate.

        alpha, C and Q each get one update; C and Q one symmetric low-rank update each.
        """
        n = self._n
        alpha = self._alpha[:n]
        inv_q = 1.0 / q_s
        L = self._L[:, :n]
        R = self._R[:, :n]
        # C update: add-step term r c c^T plus the downdate, as sum_k L_k R_k^T, R_k = +-L_k.
        np.multiply(c, math.sqrt(-r), out=L[0])
        if self._deletion == "score":
            # C-O eq. 25: alpha -= (a*/q*) Q*;  C += Q* w^T + w Q*^T = (a a^T - b b^T)
            # with w = c*/(2 q*^2) Q* - C*/q*, a = (Q* + w)/sqrt2, b = (Q* - w)/sqrt2.
            alpha -= (a_s * inv_q) * qs
            w = (0.5 * c_s * inv_q * inv_q) * qs - inv_q * cs
            np.multiply(qs + w, _SQRT_HALF, out=L[1])
            np.multiply(qs - w, _SQRT_HALF, out=L[2])
        else:
            # KL-optimal: alpha -= a*/(q*+c*) (Q*+C*);  C += Q*Q*^T/q* - t t^T/(q*+c*).
            t = qs + cs
            inv_den = 1.0 / max(q_s + c_s, _TINY)
            alpha -= (a_s * inv_den) * t
            np.multiply(qs, math.sqrt(inv_q), out=L[1])
            np.multiply(t, math.sqrt(inv_den), out=L[2])
        np.negative(L[0], out=R[0])
        R[1] = L[1]
        np.negative(L[2], out=R[2])
        ws = self._scratch(n)
        np.einsum("ki,kj->ij", L, R, out=ws)
        self._C += ws
        # Q update: add-step term e e^T / gamma, downdate -Q* Q*^T / q*.
        np.multiply(e, math.sqrt(inv_g), out=L[0])
        np.multiply(qs, math.sqrt(inv_q), out=L[1])
        R[0] = L[0]
        np.negative(L[1], out=R[1])
        np.einsum("ki,kj->ij", L[:2], R[:2], out=ws)
        self._Q += ws

    def reset(self, prior_mean: PriorMean | None = None) -> None:
        """Erase all data and install a new prior mean (DGPQ's ``GP.init(mu = Q_a)``).

        Afterwards the mean equals ``prior_mean`` and the variance equals the amplitude
        everywhere. The counters are reset too; the configuration and the allocated storage
        are kept. Cost O(1).

        Args:
            prior_mean: New prior-mean callable (n, d) -> (n,), or None for a zero prior.
        """
        if prior_mean is None and self._prior is None and self._n == 0:
            self._n_updates = 0  # already empty (the learner resets every GP per update)
            self._n_deletions = 0
            return
        self._prior = self._check_prior(prior_mean)
        self._set_size(0)
        self._n_updates = 0
        self._n_deletions = 0

    # ---------------------------------------------------------------- persistence
    def state_dict(self) -> StateDict:
        """Serialisable snapshot (arrays and scalars only; the prior mean is not included).

        Returns:
            A dict with configuration scalars (``dim``, ``length_scale`` (float, or array (d,)
            for per-dimension scales), ``amplitude``, ``noise_var``, ``budget`` (int or None),
            ``novelty_tol``, ``deletion``), bookkeeping (``format``, ``capacity``,
            ``n_updates``, ``n_deletions``) and copies of ``basis_vectors`` (n, d), ``alpha``
            (n,), ``C`` and ``Q`` (n, n).
        """
        n = self._n
        ls = self._kernel.length_scale
        return {
            "format": _FORMAT,
            "dim": self._dim,
            "length_scale": np.asarray(ls, dtype=np.float64) if isinstance(ls, tuple) else ls,
            "amplitude": self._amp,
            "noise_var": self._noise,
            "budget": self._budget,
            "novelty_tol": self._tol,
            "deletion": self._deletion,
            "capacity": self._cap,
            "n_updates": self._n_updates,
            "n_deletions": self._n_deletions,
            "basis_vectors": self._B[:n].copy(),
            "alpha": self._alpha[:n].copy(),
            "C": self._C.copy(),
            "Q": self._Q.copy(),
        }

    def load_state_dict(self, state: Mapping[str, object]) -> None:
        """Restore a snapshot made by :meth:`state_dict` exactly (the prior mean is kept).

        The configuration (kernel, noise, budget, ...) is restored too. Scalars may be given
        as 0-d arrays and arrays as nested lists (as after an ``np.savez``/``np.load`` or JSON
        round trip). After loading, predictions and further updates are bit-for-bit identical
        to those of the GP that produced the snapshot.

        Args:
            state: A mapping as returned by :meth:`state_dict`.

        Raises:
            ConfigError: If a key is missing or a value is malformed; the GP is then unchanged.
        """

        def get(key: str) -> object:
            if key not in state:
                raise ConfigError(f"state_dict: missing key {key!r}; pass a full state_dict()")
            v = state[key]
            if isinstance(v, np.ndarray) and v.ndim == 0:
                return v.item()
            return v

        fix = "pass a full, unmodified state_dict()"
        fmt = get("format")
        if fmt != _FORMAT:
            raise ConfigError(f"state_dict['format']: expected {_FORMAT!r} (got {fmt!r}); {fix}")
        kernel = _state_kernel(get, fix)
        probe = SparseOnlineGP.__new__(SparseOnlineGP)
        probe._configure(
            get("dim"), kernel, get("noise_var"), get("budget"), get("novelty_tol"), get("deletion")
        )
        d = probe._dim
        arrays = _state_arrays(get, d, fix)
        n = arrays["alpha"].shape[0]
        if probe._budget is not None and n > probe._budget:
            raise ConfigError(
                f"state_dict['basis_vectors']: {n} BVs exceed budget {probe._budget}; {fix}"
            )
        cap = integer(get("capacity"), "state_dict['capacity']", hint=fix)
        if probe._budget is not None:
            cap = probe._budget + 1
        cap = max(cap, n, 1)
        n_upd = integer(get("n_updates"), "state_dict['n_updates']", hint=fix)
        n_del = integer(get("n_deletions"), "state_dict['n_deletions']", hint=fix)

        # Validation passed: commit.
        self._configure(d, kernel, probe._noise, probe._budget, probe._tol, probe._deletion)
        if not hasattr(self, "_prior"):
            self._prior = None
        self._allocate(cap)
        B = arrays["basis_vectors"]
        self._B[:n] = B
        self._Bs[:n] = B * self._scale
        self._alpha[:n] = arrays["alpha"]
        self._set_size(n)
        self._C[...] = arrays["C"]
        self._Q[...] = arrays["Q"]
        self._n_updates = n_upd
        self._n_deletions = n_del


# --------------------------------------------------------------------------------------------
# state-dict helpers
# --------------------------------------------------------------------------------------------
def _state_kernel(get: Callable[[str], object], fix: str) -> RBFKernel:
    """The kernel of a state dict (``get`` reads one entry)."""
    ls_raw = get("length_scale")
    ls: float | tuple[float, ...]
    if isinstance(ls_raw, np.ndarray | list | tuple):
        ls = tuple(float(v) for v in np.asarray(ls_raw, dtype=np.float64).reshape(-1))
    else:
        ls = finite_real(ls_raw, "state_dict['length_scale']", fix)
    return RBFKernel(ls, finite_real(get("amplitude"), "state_dict['amplitude']", fix))


def _state_arrays(get: Callable[[str], object], d: int, fix: str) -> dict[str, FloatArray]:
    """The arrays of a state dict (``get`` reads one entry), checked.

    Checks: finite, shapes consistent with ``n`` basis vectors of dimension ``d``, ``C`` and
    ``Q`` symmetric.
    """
    arrays: dict[str, FloatArray] = {}
    for key in ("basis_vectors", "alpha", "C", "Q"):
        try:
            a = np.array(get(key), dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"state_dict[{key!r}]: not a float array ({exc}); {fix}") from None
        if not np.isfinite(a).all():
            raise ConfigError(f"state_dict[{key!r}]: contains NaN/inf; {fix}")
        arrays[key] = a
    bv = arrays["basis_vectors"]
    n = 0 if bv.size == 0 else (bv.shape[0] if bv.ndim == 2 else -1)
    expected = {"basis_vectors": (n, d), "alpha": (n,), "C": (n, n), "Q": (n, n)}
    for key, shape in expected.items():
        if n == 0 and arrays[key].size == 0:
            arrays[key] = arrays[key].reshape(shape)
        if arrays[key].shape != shape:
            raise ConfigError(
                f"state_dict[{key!r}]: expected shape {shape} (got {arrays[key].shape}); {fix}"
            )
    for key in ("C", "Q"):
        if not np.array_equal(arrays[key], arrays[key].T):
            raise ConfigError(f"state_dict[{key!r}]: must be symmetric; {fix}")
    return arrays
