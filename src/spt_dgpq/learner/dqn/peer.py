"""A standard deep-RL peer for the comparison table: DQN from Stable-Baselines3.

Needs the optional ``[peers]`` extra (``stable-baselines3`` and CPU ``torch``); both are
imported lazily inside the functions, so importing this module is always cheap and safe.

The peer is trained on the same environment as SPT-DGPQ with the same SPT reward (Eq. 9) and
the same budget, and is evaluated by the same :func:`~spt_dgpq.evaluation.evaluate`. Two
fixed, policy-preserving transformations give it the same inputs SPT-DGPQ sees internally:

* rewards are divided by the env's reward scale (``r_max`` for the SPT reward, ``d_max``
  otherwise), exactly as :class:`~spt_dgpq.learner.dgpq.agent.SPTDGPQ` normalises them; a positive
  scaling does not change the optimal policy and keeps the regression targets ``O(1)``
  (Eq. 8's ``r_max`` is in the thousands);
* observations are mapped to the learner's features ``(obs - offset) * scale`` of
  :func:`~spt_dgpq.learner.common.envinfo.default_obs_scale` (the task's characteristic box to
  ``[0, 1]``).

:class:`DQNPolicy` applies the same observation map at prediction time, so it is an ordinary
policy on the raw environment.

Hyperparameters (:data:`DQN_HYPERPARAMS`) are the usual small-control-task settings of SB3 /
rl-baselines3-zoo (CartPole, Acrobot, MountainCar), not tuned on these benchmarks: a
``[64, 64]`` MLP, Adam with learning rate ``1e-3``, a 40,000-transition replay buffer (the
whole budget), batch 64, one gradient step every 4 environment steps after 1,000 warm-up
steps (at most a quarter of the budget), a hard target-network update every 500 steps,
epsilon-greedy exploration annealed from 1 to 0.05 over the first 20 % of the budget, the
Huber loss with gradient-norm clipping at 10, and the same discount ``gamma = 0.95`` as
SPT-DGPQ. Truncation at ``T`` bootstraps (SB3's ``handle_timeout_termination``), as in
SPT-DGPQ. Training runs on the CPU with one torch thread (``torch.set_num_threads(1)``), which
makes it deterministic for a seed and makes its wall-clock time comparable with the
single-threaded SPT-DGPQ; SB3's ``set_random_seed`` also seeds Python's, NumPy's global and
torch's generators inside the training process.
"""

from __future__ import annotations

import importlib.util
import math
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.learner.common.envinfo import default_obs_scale
from spt_dgpq.rewards import SPTReward

__all__ = [
    "DQN_HYPERPARAMS",
    "PEERS_MISSING_MESSAGE",
    "DQNPeer",
    "DQNPolicy",
    "check_peers",
    "peers_available",
    "resolve_dqn_hyperparams",
    "train_dqn",
]


#: The one-line error raised when the ``[peers]`` extra is missing.
PEERS_MISSING_MESSAGE = "dqn: needs stable-baselines3 and torch; pip install 'spt-dgpq[peers]'"

#: DQN hyperparameters (see the module docstring); ``learning_starts`` is capped at a quarter
#: of the training budget and ``buffer_size`` at the budget.
DQN_HYPERPARAMS: dict[str, Any] = {
    "learning_rate": 1e-3,
    "buffer_size": 40_000,
    "learning_starts": 1_000,
    "batch_size": 64,
    "tau": 1.0,
    "gamma": 0.95,
    "train_freq": 4,
    "gradient_steps": 1,
    "target_update_interval": 500,
    "exploration_fraction": 0.2,
    "exploration_initial_eps": 1.0,
    "exploration_final_eps": 0.05,
    "max_grad_norm": 10.0,
    "net_arch": [64, 64],
}

#: ``on_checkpoint(step, policy)`` hook called every ``checkpoint_every`` steps.
CheckpointHook = Callable[[int, "DQNPolicy"], None]


def peers_available() -> bool:
    """Whether ``stable_baselines3`` and ``torch`` are installed (found, not imported)."""
    return all(
        importlib.util.find_spec(name) is not None for name in ("stable_baselines3", "torch")
    )


def check_peers() -> None:
    """Raise :class:`~spt_dgpq.ConfigError` if the ``[peers]`` extra is missing.

    Raises:
        ConfigError: ``dqn: needs stable-baselines3 and torch; pip install 'spt-dgpq[peers]'``.
    """
    if not peers_available():
        raise ConfigError(PEERS_MISSING_MESSAGE)


class DQNPolicy:
    """A trained SB3 model plus the observation map it was trained with (SB3 ``predict``).

    Args:
        model: The SB3 ``DQN`` model.
        obs_scale: Feature scale ``(obs_dim,)``.
        obs_offset: Feature offset ``(obs_dim,)``.
    """

    def __init__(self, model: Any, obs_scale: ArrayLike, obs_offset: ArrayLike) -> None:
        self.model = model
        self.obs_scale = np.asarray(obs_scale, dtype=np.float64)
        self.obs_offset = np.asarray(obs_offset, dtype=np.float64)

    def features(self, observation: ArrayLike) -> NDArray[np.float32]:
        """``(obs - offset) * scale`` as float32."""
        arr = np.asarray(observation, dtype=np.float64)
        return ((arr - self.obs_offset) * self.obs_scale).astype(np.float32)

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[Any, Any]:
        """Greedy (or epsilon-greedy) action(s) of the Q network on raw observations."""
        action, st = self.model.predict(
            self.features(observation),
            state=state,
            episode_start=episode_start,
            deterministic=deterministic,
        )
        return action, st


class DQNPeer:
    """The result of :func:`train_dqn`.

    Attributes:
        policy: The trained :class:`DQNPolicy`.
        train_time_s: Wall-clock seconds of ``model.learn``, without checkpoint evaluations.
        train_cpu_s: CPU seconds of this process in ``model.learn``, likewise.
        hyperparams: The hyperparameters used.
        reward_scale: The reward divisor used in training.
    """

    def __init__(
        self,
        policy: DQNPolicy,
        train_time_s: float,
        hyperparams: dict[str, Any],
        reward_scale: float,
        train_cpu_s: float = math.nan,
    ) -> None:
        self.policy = policy
        self.train_time_s = float(train_time_s)
        self.train_cpu_s = float(train_cpu_s)
        self.hyperparams = hyperparams
        self.reward_scale = float(reward_scale)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Save the SB3 model zip atomically (temporary file in the same folder, then rename).

        Args:
            path: Target ``.zip`` file.

        Returns:
            The written path.
        """
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.stem}.", suffix=".zip", dir=p.parent)
        os.close(fd)
        try:
            self.policy.model.save(tmp)
            os.replace(tmp, p)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return p


def resolve_dqn_hyperparams(steps: int, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """:data:`DQN_HYPERPARAMS` for a budget of ``steps`` (caps applied), plus ``overrides``.

    Raises:
        ConfigError: An unknown hyperparameter name.
    """
    hp = dict(DQN_HYPERPARAMS)
    hp["net_arch"] = list(hp["net_arch"])
    hp["learning_starts"] = min(int(hp["learning_starts"]), max(steps // 4, 1))
    hp["buffer_size"] = max(min(int(hp["buffer_size"]), steps), 1)
    if overrides:
        unknown = set(overrides) - set(DQN_HYPERPARAMS)
        if unknown:
            raise ConfigError(
                f"dqn: unknown hyperparameters {sorted(unknown)}; allowed: "
                f"{sorted(DQN_HYPERPARAMS)}"
            )
        hp.update(overrides)
    return hp


def train_dqn(
    env: gym.Env[Any, Any],
    steps: int,
    seed: int,
    log_dir: str | os.PathLike[str] | None = None,
    on_checkpoint: CheckpointHook | None = None,
    checkpoint_every: int = 0,
    hyperparams: dict[str, Any] | None = None,
) -> DQNPeer:
    """Train SB3's DQN on a reach-avoid env (same reward, rewards divided by the reward scale).

    Args:
        env: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv`; it is wrapped for
            training (reward scaling, observation features) and not modified.
        steps: Environment steps.
        seed: Seeds SB3 (networks, exploration, replay sampling) and the env's first reset.
        log_dir: Write SB3's ``progress.csv`` here.
        on_checkpoint: Called as ``on_checkpoint(step, policy)`` every ``checkpoint_every``
            steps; its time is excluded from ``train_time_s``.
        checkpoint_every: Steps between checkpoints (0 disables them).
        hyperparams: Overrides of :data:`DQN_HYPERPARAMS`.

    Returns:
        A :class:`DQNPeer`.

    Raises:
        ConfigError: If the ``[peers]`` extra is missing, or on bad arguments.
    """
    check_peers()
    try:  # the optional [peers] extra: imported only here, so the module imports without it
        import torch
        from stable_baselines3 import DQN
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.logger import Logger, configure
    except ImportError as exc:
        raise ConfigError(f"{PEERS_MISSING_MESSAGE} (import failed: {exc})") from None

    inner = _reach_avoid_env(env, steps)
    scale, offset = default_obs_scale(inner)
    r_scale = _reward_scale(inner)
    hp = resolve_dqn_hyperparams(int(steps), hyperparams)
    net_arch = list(hp.pop("net_arch"))
    policy = DQNPolicy(None, scale, offset)
    wrapped = _training_env(inner, policy, scale, r_scale)
    torch.set_num_threads(1)
    model = DQN(
        "MlpPolicy",
        wrapped,
        policy_kwargs={"net_arch": net_arch},
        seed=int(seed),
        device="cpu",
        verbose=0,
        **hp,
    )
    policy.model = model
    # without a logger of its own SB3 makes an empty SB3-<time> folder in the temp directory
    # at every learn
    model.set_logger(configure(str(log_dir), ["csv"]) if log_dir is not None else Logger(None, []))
    excluded = [0.0, 0.0]
    every = int(checkpoint_every)

    class _Checkpoints(BaseCallback):  # type: ignore[misc,unused-ignore]
        def _on_step(self) -> bool:
            if on_checkpoint is not None and every > 0 and self.num_timesteps % every == 0:
                t0, c0 = time.perf_counter(), time.process_time()
                on_checkpoint(int(self.num_timesteps), policy)
                excluded[0] += time.perf_counter() - t0
                excluded[1] += time.process_time() - c0
            return True

    if on_checkpoint is not None and every > 0:
        on_checkpoint(0, policy)
    t_start, c_start = time.perf_counter(), time.process_time()
    try:
        model.learn(total_timesteps=int(steps), callback=_Checkpoints(), log_interval=10)
    finally:
        elapsed = time.perf_counter() - t_start - excluded[0]
        cpu = time.process_time() - c_start - excluded[1]
        model.logger.close()
    hp["net_arch"] = net_arch
    return DQNPeer(policy, max(elapsed, 0.0), hp, r_scale, max(cpu, 0.0))


def _reach_avoid_env(env: gym.Env[Any, Any], steps: object) -> ReachAvoidEnv:
    """Check ``steps`` (an integer >= 1); the :class:`ReachAvoidEnv` inside ``env``."""
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ConfigError(f"steps: must be an integer >= 1 (got {steps!r})")
    inner = env.unwrapped
    if not isinstance(inner, ReachAvoidEnv):
        raise ConfigError("env: the DQN peer needs a ReachAvoidEnv (possibly wrapped)")
    return inner


def _reward_scale(inner: ReachAvoidEnv) -> float:
    """The divisor of the rewards: ``r_max`` for the SPT reward, else ``d_max``."""
    reward_fn = inner.reward_fn
    return (
        float(reward_fn.r_max)
        if isinstance(reward_fn, SPTReward)
        else float(inner.task.distance_bound)
    )


def _training_env(
    inner: ReachAvoidEnv, policy: DQNPolicy, scale: NDArray[np.float64], r_scale: float
) -> gym.Env[Any, Any]:
    """``inner`` as DQN trains on it: rewards divided by ``r_scale``, observations featurised."""
    low = np.full(scale.shape, -np.inf, dtype=np.float32)
    obs_space = gym.spaces.Box(low, -low, dtype=np.float32)
    wrapped: gym.Env[Any, Any] = gym.wrappers.TransformObservation(
        gym.wrappers.TransformReward(inner, lambda r: float(r) / r_scale),
        policy.features,
        obs_space,
    )
    return wrapped
