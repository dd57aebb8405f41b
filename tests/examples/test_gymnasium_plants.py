"""``examples/tasks/gymnasium_plants.py``: Gymnasium's own physics as user ``Dynamics``.

* each wrapper reproduces a Gymnasium rollout bit for bit (same seeds, random actions, 200
  steps); the pendulum's wrapped angle equals Gymnasium's stepped from the wrapped angle bit
  for bit, and Gymnasium's own unwrapped rollout up to rounding, modulo ``2 pi``;
* ``step_batch`` equals row-wise ``step``; the dynamics pickle (through the task file);
* the three task files load, their envs pass ``check_env``, Gymnasium's rollouts stay in
  the files' ``state_bounds``;
* ``TipHeight``: the sign of its distance agrees with ``contains``, the surrogate is a lower
  bound of the true distance (``h`` is ``sqrt(5)``-Lipschitz), ``max_distance_over_box`` bounds
  it, ``sample`` lies in the set, ``to_dict`` round-trips through ``set_from_dict``;
* bad control values are a clear error (directly, and through the env).
"""

from __future__ import annotations

import math
import pickle
import sys
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from spt_dgpq import ConfigError
from spt_dgpq.envs import TaskSpec, load_task
from spt_dgpq.sets import set_from_dict

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "tasks"
FILES = {
    "MountainCar-v0": "gym_mountain_car.toml",
    "Pendulum-v1": "gym_pendulum.toml",
    "Acrobot-v1": "gym_acrobot.toml",
}
STEPS = 200


@pytest.fixture(scope="module")
def specs() -> dict[str, TaskSpec]:
    """The three task files, loaded (and so trusted) once."""
    return {env_id: load_task(EXAMPLES / name) for env_id, name in FILES.items()}


@pytest.fixture(scope="module")
def plants(specs: dict[str, TaskSpec]) -> ModuleType:
    """``gymnasium_plants.py`` as the task files imported it (one module, one registry)."""
    return sys.modules[type(specs["MountainCar-v0"].dynamics).__module__]


def _reference(env_id: str, seed: int) -> tuple[Any, np.ndarray]:
    env = gym.make(env_id)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return env, np.array(env.unwrapped.state, dtype=np.float64)


def _control(env_id: str, action: Any) -> np.ndarray:
    return np.array(action, dtype=np.float64).reshape(1)


def _angle_gap(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


# --------------------------------------------------------------------------- the wrappers
@pytest.mark.parametrize("env_id", ["MountainCar-v0", "Acrobot-v1"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rollout_is_gymnasiums_bit_for_bit(
    specs: dict[str, TaskSpec], env_id: str, seed: int
) -> None:
    dyn = specs[env_id].build_dynamics()
    env, x = _reference(env_id, seed)
    for _ in range(STEPS):
        action = env.action_space.sample()
        env.step(action)
        x = dyn.step(x, _control(env_id, action))
        assert x.dtype == np.float64 and x.shape == (dyn.state_dim,)
        assert np.array_equal(x, np.array(env.unwrapped.state, dtype=np.float64))
    env.close()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pendulum_rollout_is_gymnasiums_with_the_angle_wrapped(
    specs: dict[str, TaskSpec], plants: ModuleType, seed: int
) -> None:
    dyn = specs["Pendulum-v1"].build_dynamics()
    assert dyn.dt == 0.05
    env, x = _reference("Pendulum-v1", seed)
    free, _ = _reference("Pendulum-v1", seed)  # Gymnasium alone, its angle never wrapped
    x[0] = plants.wrap_angle(float(x[0]))
    wraps = 0
    for _ in range(STEPS):
        action = env.action_space.sample()
        env.unwrapped.state = x.copy()  # Gymnasium's step from the wrapped state ...
        env.step(action)
        free.step(action)
        x = dyn.step(x, _control("Pendulum-v1", action))
        ref = np.array(env.unwrapped.state, dtype=np.float64)
        wraps += not -math.pi <= ref[0] < math.pi
        ref[0] = plants.wrap_angle(float(ref[0]))
        assert np.array_equal(x, ref)  # ... then the wrap: bit for bit
        assert -math.pi <= x[0] < math.pi
        th, thdot = np.asarray(free.unwrapped.state, dtype=np.float64)
        assert _angle_gap(x[0], th) < 1e-9 and abs(x[1] - thdot) < 1e-9
    assert wraps > 0, "the rollout should cross the cut at +-pi (hanging)"
    env.close()
    free.close()


def test_wrap_angle_is_half_open(plants: ModuleType) -> None:
    for theta in (math.pi, -math.pi, 3 * math.pi, -1e-300, 7.0, -7.0, 0.0):
        w = plants.wrap_angle(theta)
        assert -math.pi <= w < math.pi
        assert _angle_gap(w, theta) < 1e-12


@pytest.mark.parametrize("env_id", list(FILES))
def test_step_batch_equals_row_wise_step(specs: dict[str, TaskSpec], env_id: str) -> None:
    spec = specs[env_id]
    dyn = spec.build_dynamics()
    bounds = spec.task.state_bounds
    assert bounds is not None
    lo, hi = bounds.bounding_box()
    rng = np.random.default_rng(7)
    xs = lo + (hi - lo) * rng.random((40, dyn.state_dim))
    actions = np.asarray(spec.actions, dtype=np.float64).reshape(-1, 1)
    us = actions[rng.integers(actions.shape[0], size=40)]
    batch = dyn.step_batch(xs, us)
    rows = np.stack([dyn.step(x, u) for x, u in zip(xs, us, strict=True)])
    assert batch.dtype == np.float64 and np.array_equal(batch, rows)
    assert dyn.step_batch(xs[:0], us[:0]).shape == (0, dyn.state_dim)


@pytest.mark.parametrize("env_id", list(FILES))
def test_dynamics_pickle(specs: dict[str, TaskSpec], env_id: str) -> None:
    dyn = specs[env_id].build_dynamics()
    again = pickle.loads(pickle.dumps(dyn))
    x = np.asarray(specs[env_id].task.sample_initial(np.random.default_rng(0)), np.float64)
    u = np.asarray(specs[env_id].actions[0], dtype=np.float64).reshape(1)
    assert np.array_equal(again.step(x, u), dyn.step(x, u))


def test_a_plant_made_in_python_pickles(plants: ModuleType) -> None:
    dyn = plants.GymPendulum(g=9.81)
    again = pickle.loads(pickle.dumps(dyn))
    x, u = np.array([3.0, 0.1]), np.array([2.0])
    assert np.array_equal(again.step(x, u), dyn.step(x, u))
    assert not np.array_equal(dyn.step(x, u), plants.GymPendulum().step(x, u))


# --------------------------------------------------------------------------- the task files
@pytest.mark.parametrize("env_id", list(FILES))
def test_task_files_load_and_pass_check_env(specs: dict[str, TaskSpec], env_id: str) -> None:
    spec = specs[env_id]
    assert spec.uses_code
    assert spec.horizon == {"MountainCar-v0": 200, "Pendulum-v1": 200, "Acrobot-v1": 500}[env_id]
    env = spec.make_env()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", list(FILES))
def test_gymnasium_rollouts_stay_in_the_state_bounds(
    specs: dict[str, TaskSpec], plants: ModuleType, env_id: str
) -> None:
    bounds = specs[env_id].task.state_bounds
    assert bounds is not None
    env, x = _reference(env_id, 3)
    for _ in range(STEPS):
        env.step(env.action_space.sample())
        x = np.array(env.unwrapped.state, dtype=np.float64)
        if env_id == "Pendulum-v1":
            x[0] = plants.wrap_angle(float(x[0]))
        assert bounds.contains(x)
    env.close()


def test_the_acrobot_target_is_the_user_set_type(specs: dict[str, TaskSpec]) -> None:
    target = specs["Acrobot-v1"].task.target
    assert type(target).__name__ == "TipHeight"
    assert specs["Acrobot-v1"].to_dict(False)["target"] == {"type": "tip_height", "threshold": 1.0}
    assert TaskSpec.from_dict(specs["Acrobot-v1"].to_dict()) == specs["Acrobot-v1"]


# --------------------------------------------------------------------------- TipHeight
def test_tip_height_distance_sign_contains_and_lipschitz(plants: ModuleType) -> None:
    s = plants.TipHeight(1.0)
    lo, hi = s.bounding_box()
    rng = np.random.default_rng(1)
    xs = lo + (hi - lo) * rng.random((4000, 4))
    d, inside = s.distance(xs), s.contains(xs)
    h = -np.cos(xs[:, 0]) - np.cos(xs[:, 0] + xs[:, 1])
    assert np.array_equal(inside, d <= 0.0) and np.array_equal(inside, h >= 1.0)
    assert 0 < inside.mean() < 1
    assert isinstance(s.distance(xs[0]), float) and isinstance(s.contains(xs[0]), bool)
    # |h(x) - h(y)| <= sqrt(5) |x - y|: the surrogate never exceeds the true distance
    ys = xs + rng.normal(scale=0.3, size=xs.shape)
    hy = -np.cos(ys[:, 0]) - np.cos(ys[:, 0] + ys[:, 1])
    assert np.all(np.abs(h - hy) <= math.sqrt(5.0) * np.linalg.norm(xs - ys, axis=1) + 1e-12)
    # the surrogate is at most the distance to any sampled point of the set
    members = s.sample(rng, 2000)
    outside = xs[~inside][:200]
    true_upper = np.min(np.linalg.norm(outside[:, None, :2] - members[None, :, :2], axis=2), 1)
    assert np.all(s.distance(outside) <= true_upper + 1e-12)


def test_tip_height_sample_bound_and_round_trip(plants: ModuleType) -> None:
    s = plants.TipHeight(threshold=0.5)
    rng = np.random.default_rng(2)
    pts = s.sample(rng, 300)
    lo, hi = s.bounding_box()
    assert pts.shape == (300, 4) and np.all(s.contains(pts))
    assert np.all((pts >= lo) & (pts <= hi))
    for _ in range(50):
        a, b = np.sort(lo + (hi - lo) * rng.random((2, 4)), axis=0)
        inner = a + (b - a) * rng.random((200, 4))
        assert np.max(s.distance(inner)) <= s.max_distance_over_box(a, b)
    assert s.max_distance_over_box(lo, hi) <= (0.5 + 2.0) / math.sqrt(5.0) + 1e-9
    back = set_from_dict(s.to_dict())
    assert type(back).__name__ == "TipHeight" and back.to_dict() == s.to_dict()
    assert s.to_dict() == {"type": "tip_height", "threshold": 0.5}
    with pytest.raises(ConfigError, match=r"^threshold"):
        plants.TipHeight(2.5)
    with pytest.raises(ConfigError, match="tip_height"):
        set_from_dict({"type": "tip_height", "threshold": 1.0, "height": 2})


# --------------------------------------------------------------------------- bad controls
@pytest.mark.parametrize(
    ("cls", "bad"),
    [
        ("GymMountainCar", [0.5]),
        ("GymMountainCar", [3.0]),
        ("GymMountainCar", [-1.0]),
        ("GymMountainCar", [math.nan]),
        ("GymAcrobot", [1.5]),
        ("GymAcrobot", [0.0, 1.0]),
        ("GymPendulum", [math.inf]),
        ("GymPendulum", [1.0, 2.0]),
    ],
)
def test_bad_controls_are_a_clear_error(plants: ModuleType, cls: str, bad: list[float]) -> None:
    dyn = getattr(plants, cls)()
    x = np.zeros(dyn.state_dim)
    with pytest.raises(ValueError, match=f"^{cls}: "):
        dyn.step(x, np.array(bad))


def test_a_task_file_with_other_actions_fails_at_the_first_step(
    specs: dict[str, TaskSpec],
) -> None:
    env = specs["MountainCar-v0"].make_env(actions=[-1.0, 0.0, 1.0])
    env.reset(seed=0)
    with pytest.raises(ConfigError, match=r"GymMountainCar\.step.*action index 0, 1 or 2"):
        env.step(0)
    env.close()
