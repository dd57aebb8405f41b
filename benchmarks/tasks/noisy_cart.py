"""A user-written plant with process noise: the damped cart of ``double_integrator.toml``.

State ``(x, v)``: position (m) and velocity (m/s); control ``u``: the commanded acceleration
(m/s^2), held for one step of ``dt = 0.1`` s. The noise-free model is the one of
``double_integrator.toml`` (``A = [[0, 1], [0, -0.2]]``, ``B = [0, 1]``, ``dt = 0.1``), a cart
on a rail with viscous friction, ``x' = v``, ``v' = u - 0.2 v``, discretised by the exact
zero-order hold ``[[Ad, Bd], [0, 1]] = expm([[A, B], [0, 0]] dt)`` (computed here with
:func:`scipy.linalg.expm`, as the library does for ``type = "linear"``)::

    Ad = [[1, (1 - e^(-0.2 dt)) / 0.2], [0, e^(-0.2 dt)]]
    Bd = [(dt - (1 - e^(-0.2 dt)) / 0.2) / 0.2, (1 - e^(-0.2 dt)) / 0.2]

After that step, every step adds Gaussian process noise to the velocity only,

    ``v_{k+1} += sigma * sqrt(dt) * n_k``,   ``n_k ~ N(0, 1)`` independent,

the increment of a Brownian motion of intensity ``sigma`` (m/s per sqrt(s)) over one step,
so the velocity's noise has standard deviation ``sigma sqrt(dt)`` (m/s) per step. For
reference, the largest action ``|u| = 1`` changes the velocity by
``(1 - e^(-0.02)) / 0.2 = 0.0990`` m/s in one step (from rest).

The noise comes from the object's own :class:`numpy.random.Generator`, made from ``seed``
when the object is built. A task file builds one object per environment, so every fresh
environment (and every copy rebuilt from the task file in a worker process: a pickled
object is rebuilt from its keyword arguments, with a fresh generator) replays the same noise
sequence, one draw per call of :meth:`NoisyCart.step` and one per row of
:meth:`NoisyCart.step_batch`. ``env.reset(seed=...)`` does not reseed it: the noise of an
episode depends on how many steps the object has taken before, not on the reset seed (so
``gymnasium.utils.env_checker.check_env`` reports an env with ``sigma > 0`` as not step
deterministic: the same reset seed and action give another next state). The training env and
every evaluation env of a run start the same sequence, and so do all training seeds of
``compare`` (the noise seed is the task file's ``seed``, not the training seed). With
``sigma = 0`` nothing is drawn and the plant equals ``double_integrator.toml``'s step for step.

The class declares **no** step bounds (the noise is unbounded), so the exact oracle treats
it as a black box: its search has no lower bound (IDA* "with none bound"), proves nothing
at ``T = 60`` (at ``compare``'s default budget of 1,000,000 nodes per start it refutes
lengths up to 12, while the noise-free optima of the held-out starts are about 30 to 40
steps), and ``compare`` / ``spt-dgpq oracle`` answer every start with the grid solver:
status ``approximate``, never ``proved``. What the answers mean:

* ``sigma = 0``: the plant is the deterministic cart, and the answers are the grid solver's
  upper bounds (replayed witnesses) and values for the noise-free plant. Proved optima of
  the same held-out starts come from ``double_integrator.toml`` (a ``type = "linear"`` plant,
  for which the library proves them).
* ``sigma > 0``: nothing the oracle reports is an optimum of the noisy plant, or an
  expectation over its noise. Every call of ``step_batch`` / ``step`` draws new noise from
  the one generator of the dynamics object the oracle was given. The grid solver computes
  each (grid node, action) successor once, so its dynamic program sees *one* frozen noise
  draw per node and action; its greedy witness is rolled out with :meth:`NoisyCart.step`
  under the draws that follow. The "best known" reach time in ``compare`` (``optimal``,
  ``mean_upper_bound``, the denominator of ``time_over_bound``) is the smaller of the exact
  search's and the grid's sequence lengths: the length of an action sequence that reached
  the target under *one* realisation of the noise (it may miss under another, and it may
  be shorter than the noise-free optimum). The exact search's own sequence is found on
  noisy expansions and replayed with fresh draws, so it often fails that replay (its
  ``method`` then says ``WARNING: witness failed the scalar replay``); its length still
  enters that minimum.
* Which realisation that is depends on how the oracle runs: ``compare`` gives the search
  and then the grid the same object (the grid's draws follow the search's), ``spt-dgpq
  oracle`` gives the grid a fresh one, and with ``spt-dgpq oracle --jobs N`` (``N > 1``)
  each worker process gets a fresh copy (rebuilt from the task file); a resumed ``compare``
  (its oracle saves every 50 starts) gives the rest a fresh object too. For a fixed command
  run once, the answers are reproducible.

Use it from ``noisy_cart_low.toml`` / ``noisy_cart_high.toml`` next to this file::

    spt-dgpq compare --task benchmarks/tasks/noisy_cart_low.toml

or in Python: ``ReachAvoidEnv(NoisyCart(sigma=0.00626, seed=0), task, actions=[-1.0, 0.0, 1.0])``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

__all__ = ["DAMPING", "DT", "NoisyCart"]

FloatArray = NDArray[np.float64]

#: Viscous friction coefficient (1/s): ``v' = u - DAMPING v`` (``double_integrator.toml``).
DAMPING = 0.2
#: Sampling period (s) of ``double_integrator.toml``.
DT = 0.1


def _zoh(damping: float, dt: float) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order hold ``(Ad (2, 2), Bd (2, 1))`` of ``x' = v, v' = u - damping v``."""
    aug = np.zeros((3, 3))
    aug[0, 1] = 1.0  # x' = v
    aug[1, 1] = -damping  # v' = -damping v ...
    aug[1, 2] = 1.0  # ... + u
    phi = scipy.linalg.expm(aug * dt)
    return np.ascontiguousarray(phi[:2, :2]), np.ascontiguousarray(phi[:2, 2:])


class NoisyCart:
    """The damped cart ``x' = v, v' = u - 0.2 v`` (exact ZOH) with Gaussian velocity noise.

    Args:
        sigma: Noise intensity (m/s per sqrt(s)), finite and ``>= 0``; each step adds
            ``sigma * sqrt(dt) * N(0, 1)`` m/s to the velocity. ``0`` (the default): the
            noise-free cart, no draws.
        seed: Seed of the noise generator (an integer ``>= 0``).

    Raises:
        ValueError: A negative, non-finite or non-numeric ``sigma``, or a ``seed`` that is
            not a non-negative integer.
    """

    def __init__(self, sigma: float = 0.0, seed: int = 0) -> None:
        """Validate the arguments, build the ZOH matrices and the noise generator."""
        if isinstance(sigma, bool) or not (
            isinstance(sigma, (int, float)) and math.isfinite(sigma) and sigma >= 0
        ):
            raise ValueError(f"sigma: must be a finite number >= 0 (got {sigma!r})")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed: must be an integer >= 0 (got {seed!r})")
        self.sigma = float(sigma)
        self.seed = int(seed)
        self._dt = DT
        self.Ad, self.Bd = _zoh(DAMPING, DT)
        #: Standard deviation (m/s) of one step's velocity noise, ``sigma * sqrt(dt)``.
        self.step_std = self.sigma * math.sqrt(self._dt)
        self._rng = np.random.default_rng(self.seed)

    @property
    def state_dim(self) -> int:
        """2: ``(x, v)``."""
        return 2

    @property
    def control_dim(self) -> int:
        """1: the commanded acceleration."""
        return 1

    @property
    def dt(self) -> float:
        """Sampling period (s)."""
        return self._dt

    def step_batch(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """Vectorised step: ``(n, 2)`` states, ``(n, 1)`` controls -> ``(n, 2)``.

        ``x Ad^T + u Bd^T``, then (``sigma > 0``) one independent normal draw per row added
        to the velocity, scaled by :attr:`step_std`.
        """
        xs = np.asarray(x, dtype=np.float64)
        us = np.asarray(u, dtype=np.float64)
        out: FloatArray = xs @ self.Ad.T + us @ self.Bd.T
        if self.sigma > 0.0:
            out[:, 1] += self.step_std * self._rng.standard_normal(out.shape[0])
        return out

    def step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """One step from ``(2,)`` under ``(1,)``: ``Ad x + Bd u``, plus one velocity draw."""
        xs = np.asarray(x, dtype=np.float64)
        us = np.asarray(u, dtype=np.float64).reshape(1)
        out: FloatArray = self.Ad @ xs + self.Bd @ us
        if self.sigma > 0.0:
            out[1] += self.step_std * float(self._rng.standard_normal())
        return out

    def __repr__(self) -> str:
        """``NoisyCart(sigma=..., seed=...)``."""
        return f"NoisyCart(sigma={self.sigma}, seed={self.seed})"
