"""``benchmarks/tasks/noisy_cart.py``: the damped cart of ``double_integrator.toml`` with noise.

* with ``sigma = 0`` it is the library's double integrator (``double_integrator.toml``) step
  for step: the same states to ``1e-12`` over a 60-step random-action rollout, in ``step``,
  ``step_batch`` and through the env;
* with ``sigma > 0`` the same seed gives the same rollout and another seed another one; the
  velocity noise has standard deviation ``sigma sqrt(dt)`` (within 5 % over 20,000 steps) and
  touches only the velocity; ``step_batch`` rows are independent draws;
* both task files load, carry the documented ``sigma`` (2 % and 10 % of one step's velocity
  change under the largest action) and their envs pass ``check_env`` when declared
  nondeterministic; undeclared, Gymnasium's step-determinism check fails, as it must for a
  plant whose noise ``env.reset(seed=...)`` does not reseed; the noise-free env passes as is.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from spt_dgpq.envs import ReachAvoidEnv, TaskSpec, load_task

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples" / "tasks"
TASKS = ROOT / "benchmarks" / "tasks"
FILES = {"low": "noisy_cart_low.toml", "high": "noisy_cart_high.toml"}
SHARE = {"low": 0.02, "high": 0.10}  # one step's noise std / one full push's velocity change
STEPS = 60


@pytest.fixture(scope="module")
def specs() -> dict[str, TaskSpec]:
    """The two noisy task files and ``double_integrator.toml``, loaded once."""
    out = {level: load_task(TASKS / name) for level, name in FILES.items()}
    out["linear"] = load_task(EXAMPLES / "double_integrator.toml")
    return out


@pytest.fixture(scope="module")
def cart(specs: dict[str, TaskSpec]) -> ModuleType:
    """``noisy_cart.py`` as the task files imported it."""
    return sys.modules[type(specs["low"].dynamics).__module__]


def _actions(seed: int, n: int = STEPS) -> np.ndarray:
    return np.random.default_rng(seed).choice([-1.0, 0.0, 1.0], size=(n, 1))


def _rollout(dyn: Any, x0: np.ndarray, us: np.ndarray) -> np.ndarray:
    xs = [np.asarray(x0, dtype=np.float64)]
    for u in us:
        xs.append(dyn.step(xs[-1], u))
    return np.array(xs)


# --------------------------------------------------------------------------- sigma = 0
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_cart_is_the_double_integrator(
    specs: dict[str, TaskSpec], cart: ModuleType, seed: int
) -> None:
    lib = specs["linear"].build_dynamics()  # LinearSystem from double_integrator.toml
    mine = cart.NoisyCart(sigma=0.0, seed=seed)
    assert (mine.state_dim, mine.control_dim, mine.dt) == (lib.state_dim, lib.control_dim, lib.dt)
    np.testing.assert_allclose(mine.Ad, lib.Ad, rtol=0, atol=1e-15)  # type: ignore[attr-defined]
    np.testing.assert_allclose(mine.Bd, lib.Bd, rtol=0, atol=1e-15)  # type: ignore[attr-defined]
    x0 = specs["linear"].task.sample_initial(np.random.default_rng(seed), 1)[0]
    us = _actions(seed)
    np.testing.assert_allclose(_rollout(mine, x0, us), _rollout(lib, x0, us), rtol=0, atol=1e-12)
    xs = np.random.default_rng(seed).uniform(-3.0, 3.0, size=(STEPS, 2))
    np.testing.assert_allclose(mine.step_batch(xs, us), lib.step_batch(xs, us), rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_noise_free_env_equals_the_double_integrator_env(
    specs: dict[str, TaskSpec], cart: ModuleType, seed: int
) -> None:
    lin = specs["linear"]
    ref = lin.make_env().unwrapped
    env = ReachAvoidEnv(cart.NoisyCart(sigma=0.0), lin.task, lin.actions)
    assert isinstance(ref, ReachAvoidEnv)
    ref.reset(seed=seed)
    env.reset(seed=seed)
    np.testing.assert_array_equal(env.state, ref.state)  # the same start
    rng = np.random.default_rng(seed)
    for _ in range(STEPS):
        a = int(rng.integers(3))
        _, r1, term1, trunc1, _ = ref.step(a)
        _, r2, term2, trunc2, _ = env.step(a)
        np.testing.assert_allclose(env.state, ref.state, rtol=0, atol=1e-12)
        assert (term2, trunc2) == (term1, trunc1) and r2 == pytest.approx(r1, abs=1e-9)
        if term1 or trunc1:
            break


def test_noise_free_cart_draws_nothing(cart: ModuleType) -> None:
    dyn = cart.NoisyCart()
    state = dyn._rng.bit_generator.state
    dyn.step(np.zeros(2), np.ones(1))
    dyn.step_batch(np.zeros((5, 2)), np.ones((5, 1)))
    assert dyn._rng.bit_generator.state == state


# --------------------------------------------------------------------------- sigma > 0
def test_same_seed_same_rollout_other_seed_another(cart: ModuleType) -> None:
    x0, us = np.array([-2.0, 0.0]), _actions(7)
    a = _rollout(cart.NoisyCart(sigma=0.0313, seed=3), x0, us)
    b = _rollout(cart.NoisyCart(sigma=0.0313, seed=3), x0, us)
    c = _rollout(cart.NoisyCart(sigma=0.0313, seed=4), x0, us)
    clean = _rollout(cart.NoisyCart(), x0, us)
    np.testing.assert_array_equal(a, b)
    assert np.all(a[1:, 1] != c[1:, 1])  # every velocity differs
    assert np.all(a[1:, 1] != clean[1:, 1])
    np.testing.assert_array_equal(a[1, 0], clean[1, 0])  # the first step's noise is on v only


def test_fresh_envs_replay_the_same_noise(specs: dict[str, TaskSpec]) -> None:
    runs = []
    for _ in range(2):
        env = specs["high"].make_env()
        env.reset(seed=5)
        runs.append(np.array([env.step(1)[0] for _ in range(10)]))
        env.close()
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("sigma", [0.00626, 0.0313, 1.0])
def test_velocity_noise_has_the_stated_std(cart: ModuleType, sigma: float) -> None:
    n = 20_000
    noisy, clean = cart.NoisyCart(sigma=sigma, seed=11), cart.NoisyCart()
    rng = np.random.default_rng(12)
    xs = rng.uniform(-2.0, 2.0, size=(n, 2))
    us = rng.choice([-1.0, 0.0, 1.0], size=(n, 1))
    noise = np.array([noisy.step(x, u) - clean.step(x, u) for x, u in zip(xs, us, strict=True)])
    expected = sigma * math.sqrt(cart.DT)
    assert noisy.step_std == pytest.approx(expected)
    assert np.all(noise[:, 0] == 0.0)  # the position gets no noise in the step it is drawn
    assert abs(noise[:, 1].std() / expected - 1.0) < 0.05
    assert abs(noise[:, 1].mean()) < 4 * expected / math.sqrt(n)


def test_step_batch_rows_are_independent_draws(cart: ModuleType) -> None:
    n, sigma = 4000, 0.0313
    dyn, clean = cart.NoisyCart(sigma=sigma, seed=2), cart.NoisyCart()
    xs, us = np.tile([-2.0, 0.1], (n, 1)), np.ones((n, 1))  # one state, one action, n times
    first = dyn.step_batch(xs, us) - clean.step_batch(xs, us)
    second = dyn.step_batch(xs, us) - clean.step_batch(xs, us)
    expected = sigma * math.sqrt(cart.DT)
    assert np.all(first[:, 0] == 0.0)
    assert len(np.unique(first[:, 1])) == n  # no two rows share a draw
    assert abs(first[:, 1].std() / expected - 1.0) < 0.05
    lag = np.corrcoef(first[:-1, 1], first[1:, 1])[0, 1]  # neighbouring rows
    across = np.corrcoef(first[:, 1], second[:, 1])[0, 1]  # the same row, the next call
    assert abs(lag) < 4 / math.sqrt(n) and abs(across) < 4 / math.sqrt(n)
    # row i gets the draw the i-th of n calls of step would get (one stream, in order)
    singles = cart.NoisyCart(sigma=sigma, seed=2)
    by_step = np.array([singles.step(x, u) for x, u in zip(xs[:50], us[:50], strict=True)])
    np.testing.assert_allclose(by_step, first[:50] + clean.step_batch(xs[:50], us[:50]), atol=1e-15)


@pytest.mark.parametrize(
    "bad", [{"sigma": -0.1}, {"sigma": math.nan}, {"sigma": True}, {"seed": -1}, {"seed": 1.5}]
)
def test_bad_arguments_are_refused(cart: ModuleType, bad: dict[str, Any]) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        cart.NoisyCart(**bad)


# --------------------------------------------------------------------------- the task files
@pytest.mark.parametrize("level", list(FILES))
def test_task_files_are_the_double_integrator_with_noise(
    specs: dict[str, TaskSpec], cart: ModuleType, level: str
) -> None:
    spec, lin = specs[level], specs["linear"]
    assert spec.uses_code and isinstance(spec.dynamics, cart.NoisyCart)
    mine, theirs = spec.to_dict(False), lin.to_dict(False)
    for key in ("horizon", "actions", "safety_margin", "initial_set", "target", "unsafe"):
        assert mine[key] == theirs[key], key
    assert mine["state_bounds"] == theirs["state_bounds"]
    bd = lin.build_dynamics().Bd  # type: ignore[attr-defined]
    push = float(bd[1, 0]) * max(abs(a) for a in lin.actions)  # 0.0990 m/s
    share = spec.dynamics.step_std / push
    assert share == pytest.approx(SHARE[level], rel=0.01)


@pytest.mark.parametrize("level", list(FILES))
def test_task_file_envs_pass_check_env_declared_nondeterministic(
    specs: dict[str, TaskSpec], level: str
) -> None:
    undeclared = specs[level].make_env()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(AssertionError, match="Deterministic step observations"):
            check_env(undeclared, skip_render_check=True)
    undeclared.close()
    spec = dataclasses.replace(gym.spec("spt_dgpq/Task-v0"), nondeterministic=True)
    env = gym.make(spec, task=specs[level])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
    env.close()


def test_noise_free_env_passes_check_env(specs: dict[str, TaskSpec], cart: ModuleType) -> None:
    lin = specs["linear"]
    env = ReachAvoidEnv(cart.NoisyCart(sigma=0.0), lin.task, lin.actions)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
