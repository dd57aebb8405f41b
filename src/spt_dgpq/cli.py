"""The ``spt-dgpq`` command line: train, evaluate, bounds, a demo and the benchmark list.

Commands:

* ``spt-dgpq train``: learn an SPT-DGPQ agent on a registered reach-avoid env and write a
  run directory (``model.zip``, ``config.json``, ``versions.json``, ``progress.csv``,
  ``train_stats.json``; see :mod:`spt_dgpq.runs`); ``--checkpoint-every N`` adds an atomic
  ``checkpoint.zip`` and ``train --resume RUN_DIR`` continues an interrupted run from it
  (with the same result as an uninterrupted run);
* ``spt-dgpq evaluate RUN_DIR``: re-make the env from ``config.json``, load the model and
  write ``eval/metrics.json`` and ``eval/episodes.csv``;
* ``spt-dgpq bound``: the paper's Eq. 8 ``r_max`` bound, the Lemma 1 monotonicity bound and
  Lemma 2's ``eps_rec`` (Eq. 12);
* ``spt-dgpq demo``: the main job on a small default (random policy vs. a short SPT-DGPQ
  training on the three benchmarks, as a Markdown table);
* ``spt-dgpq envs``: the registered benchmarks with their default settings;
* ``spt-dgpq reproduce``: the paper's Table II (SPT-DGPQ, phi-reward, d-reward and a DQN
  peer on the three benchmarks over several seeds) with figures, in parallel and resumable
  (see :mod:`spt_dgpq.reproduce`);
* ``spt-dgpq sweep SPEC``: a grid / random search over envs, rewards, learner settings and
  seeds on a process pool or Ray, resumable, with tables aggregated over seeds (see
  :mod:`spt_dgpq.sweep`).

Every user error (:class:`~spt_dgpq.ConfigError`, :class:`~spt_dgpq.SaveFileError`, bad
options) prints one line ``error: <message>`` to stderr and exits with code 2, without a
traceback. Evaluation seeds default to ``1_000_000 + training seed``
(:data:`EVAL_SEED_OFFSET`), which keeps them disjoint from the training seeds ``0..999_999``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import click
import numpy as np
from numpy.typing import NDArray

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json
from spt_dgpq._version import __version__
from spt_dgpq.runs import make_run_dir, read_run_config, write_run_metadata

if TYPE_CHECKING:
    import gymnasium as gym

    from spt_dgpq.evaluation import EvaluationResult

__all__ = [
    "DEFAULT_ENV",
    "EVAL_SEED_OFFSET",
    "REWARDS",
    "UniformRandomPolicy",
    "env_settings",
    "main",
    "make_env",
    "parse_env_kwargs",
    "parse_overrides",
]

#: Environment trained by default.
DEFAULT_ENV = "spt_dgpq/DCMotor-v0"
#: Evaluation seeds default to ``EVAL_SEED_OFFSET + training seed`` (disjoint from training).
EVAL_SEED_OFFSET = 1_000_000
#: Reward names accepted by ``--reward``.
REWARDS = ("spt", "phi", "distance")

_MODEL_FILE = "model.zip"
_STATS_FILE = "train_stats.json"
_CHECKPOINT_FILE = "checkpoint.zip"
_EVAL_DIR = "eval"


# --------------------------------------------------------------------------- error handling


def _one_line(message: object) -> str:
    return " ".join(str(message).split()) or "unknown error"


def _fail(message: object, code: int = 2) -> NoReturn:
    click.echo(f"error: {_one_line(message)}", err=True)
    sys.exit(code)


class _Main(click.Group):
    """A group whose :meth:`main` turns every user error into ``error: <message>`` + exit 2."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        """Run the CLI; with ``standalone_mode=False`` exceptions propagate as in click."""
        if not standalone_mode:
            return super().main(
                args=args,
                prog_name=prog_name,
                complete_var=complete_var,
                standalone_mode=False,
                **extra,
            )
        try:
            rv = super().main(
                args=args,
                prog_name=prog_name,
                complete_var=complete_var,
                standalone_mode=False,
                **extra,
            )
        except click.exceptions.Abort as exc:
            if isinstance(exc.__cause__, KeyboardInterrupt):
                _fail("interrupted", 130)
            _fail("aborted", 1)
        except click.UsageError as exc:
            hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
            _fail(f"{exc.format_message()}{hint}", 2)
        except click.ClickException as exc:
            _fail(exc.format_message(), 2)
        except ConfigError as exc:  # includes SaveFileError
            _fail(exc, 2)
        except OSError as exc:
            where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
            _fail(f"{exc.strerror or exc}{where}", 2)
        sys.exit(rv if isinstance(rv, int) and not isinstance(rv, bool) else 0)


# --------------------------------------------------------------------------- helpers


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """Parse ``--set KEY=VALUE`` items into learner-config overrides.

    Keys are :class:`~spt_dgpq.agent.DGPQConfig` field names (``-`` may stand for ``_``);
    values are parsed as JSON (``0.9``, ``[0.1, 0.2]``, ``null``), falling back to the raw
    string (``metric=l2``). A repeated key keeps the last value.

    Args:
        items: The ``KEY=VALUE`` strings.

    Returns:
        ``{field: value}``.

    Raises:
        ConfigError: On a malformed item or an unknown key (the key is named).
    """
    from spt_dgpq.agent import DGPQConfig

    allowed = sorted(f.name for f in fields(DGPQConfig))
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise ConfigError(f"--set: expected KEY=VALUE (got {item!r}); e.g. --set gamma=0.9")
        if key not in allowed:
            raise ConfigError(
                f"--set: unknown learner setting {key!r}; allowed: {', '.join(allowed)}"
            )
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw.strip()
    return out


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """Parse ``--env-kwargs`` (a JSON object of ``gymnasium.make`` keyword arguments).

    Args:
        text: The JSON text, or ``None`` for no kwargs.

    Returns:
        The kwargs dict.

    Raises:
        ConfigError: On invalid JSON, a non-object, or a ``reward`` key (use ``--reward``).
    """
    if text is None:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"--env-kwargs: not valid JSON ({exc.msg} at character {exc.pos}); "
            "pass an object such as '{\"horizon\": 50}'"
        ) from None
    if not isinstance(value, dict):
        raise ConfigError(
            f"--env-kwargs: must be a JSON object (got {type(value).__name__}); "
            "pass e.g. '{\"horizon\": 50}'"
        )
    if "reward" in value:
        raise ConfigError(
            "--env-kwargs: 'reward' is chosen with --reward; pass reward arguments as "
            "'{\"reward_kwargs\": {...}}'"
        )
    return value


def make_env(
    env_id: str, reward: str = "spt", env_kwargs: dict[str, Any] | None = None
) -> gym.Env[Any, Any]:
    """``gymnasium.make(env_id, reward=reward, **env_kwargs)`` for a reach-avoid env.

    Args:
        env_id: A registered id (the benchmarks register on ``import spt_dgpq.envs``).
        reward: ``"spt"``, ``"phi"`` or ``"distance"``.
        env_kwargs: Further constructor arguments.

    Returns:
        The env (its ``unwrapped`` is a :class:`~spt_dgpq.envs.ReachAvoidEnv`).

    Raises:
        ConfigError: Unknown id, a non reach-avoid env, or bad kwargs.
    """
    import gymnasium as gym

    from spt_dgpq.envs import BENCHMARK_IDS, ReachAvoidEnv  # importing registers the ids

    kwargs = dict(env_kwargs or {})
    if "reward" in kwargs:
        raise ConfigError("--env-kwargs: 'reward' is chosen with --reward")
    known = f"registered benchmarks: {', '.join(BENCHMARK_IDS)} (see `spt-dgpq envs`)"
    try:
        spec = gym.spec(env_id)
    except gym.error.Error as exc:
        raise ConfigError(f"--env: unknown environment {env_id!r} ({exc}); {known}") from None
    entry = spec.entry_point
    if isinstance(entry, str):
        try:
            cls = gym.envs.registration.load_env_creator(entry)
        except (ImportError, AttributeError, ValueError) as exc:
            raise ConfigError(f"--env: cannot load {env_id!r} ({exc}); {known}") from None
        if not (isinstance(cls, type) and issubclass(cls, ReachAvoidEnv)):
            raise ConfigError(
                f"--env: {env_id!r} is not a reach-avoid environment (a ReachAvoidEnv); {known}"
            )
    try:
        env = gym.make(env_id, reward=reward, **kwargs)
    except ConfigError:
        raise
    except gym.error.Error as exc:
        raise ConfigError(f"--env: cannot make {env_id!r} ({exc})") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"--env-kwargs: invalid arguments for {env_id!r} ({exc})") from None
    if not isinstance(env.unwrapped, ReachAvoidEnv):
        env.close()
        raise ConfigError(f"--env: {env_id!r} is not a reach-avoid environment; {known}")
    return env


def _build_agent(env: gym.Env[Any, Any], seed: int, overrides: dict[str, Any]) -> Any:
    from spt_dgpq.agent import SPTDGPQ

    try:
        return SPTDGPQ(env, seed=seed, **overrides)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"--set: invalid learner setting ({exc})") from None


def _num(x: float, digits: int = 4) -> str:
    if math.isinf(x):
        return "inf"
    return f"{x:.{digits}g}"


def _vec(v: Sequence[float]) -> str:
    return "[" + ", ".join(_num(float(x)) for x in v) + "]"


def _describe_set(spec: dict[str, Any]) -> str:
    kind = spec.get("type")
    if kind == "ball":
        return f"ball(center={_vec(spec['center'])}, radius={_num(spec['radius'])})"
    if kind == "box":
        return f"box({_vec(spec['low'])} .. {_vec(spec['high'])})"
    if kind == "pendulum_start":
        return f"pendulum(theta={_vec(spec['theta'])}, theta_dot={_vec(spec['theta_dot'])})"
    return json.dumps(spec, separators=(",", ":"))


def env_settings(env: gym.Env[Any, Any]) -> dict[str, Any]:
    """The settings of a reach-avoid env as a JSON-friendly dict.

    Args:
        env: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv`.

    Returns:
        ``class``, ``state_dim``, ``obs_dim``, ``n_actions``, ``actions``, ``horizon``
        (``T``), ``dt``, ``d_max``, ``r_max`` (``None`` for non-SPT rewards), ``reward``,
        ``safety_margin`` and the ``initial_set``, ``target`` and ``unsafe`` descriptions.
    """
    from spt_dgpq.envs import ReachAvoidEnv

    inner = env.unwrapped
    if not isinstance(inner, ReachAvoidEnv):
        raise ConfigError("env: not a ReachAvoidEnv")
    task = inner.task
    controls = inner.actions
    actions: list[Any] = controls[:, 0].tolist() if controls.shape[1] == 1 else controls.tolist()
    r_max = getattr(inner.reward_fn, "r_max", None)
    return {
        "class": type(inner).__name__,
        "state_dim": int(task.dim),
        "obs_dim": int(np.prod(inner.observation_space.shape or (0,))),
        "n_actions": int(controls.shape[0]),
        "actions": actions,
        "horizon": int(inner.horizon),
        "dt": float(inner.dynamics.dt),
        "d_max": float(task.distance_bound),
        "r_max": None if r_max is None else float(r_max),
        "reward": inner.reward_fn.to_dict(),
        "safety_margin": float(task.safety_margin),
        "initial_set": task.initial_set.to_dict(),
        "target": task.target.to_dict(),
        "unsafe": task.unsafe.to_dict(),
    }


def _settings_lines(env_id: str, s: dict[str, Any]) -> list[str]:
    acts = ", ".join(_num(a) if isinstance(a, float) else str(a) for a in s["actions"])
    r_max = "n/a" if s["r_max"] is None else f"{s['r_max']:.1f}"
    return [
        f"{env_id}  ({s['class']})",
        f"  state dim {s['state_dim']}, obs dim {s['obs_dim']}, {s['n_actions']} actions "
        f"[{acts}], T = {s['horizon']}, dt = {_num(s['dt'])} s",
        f"  d_max = {s['d_max']:.4f}, r_max = {r_max} (reward {s['reward'].get('name')}), "
        f"safety margin = {_num(s['safety_margin'])}",
        f"  start {_describe_set(s['initial_set'])}; target {_describe_set(s['target'])}; "
        f"unsafe {_describe_set(s['unsafe'])}",
    ]


class UniformRandomPolicy:
    """Uniformly random actions from a seeded :class:`numpy.random.Generator` (SB3 ``predict``).

    Args:
        n_actions: Number of discrete actions.
        seed: Seed of the generator.
    """

    def __init__(self, n_actions: int, seed: int | None = None) -> None:
        if n_actions < 1:
            raise ConfigError(f"n_actions: must be >= 1 (got {n_actions})")
        self.n_actions = int(n_actions)
        self.rng = np.random.default_rng(seed)

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.int64], None]:
        """A random action (0-d array) or one per row of a batch (``(n,)``)."""
        obs = np.asarray(observation)
        if obs.ndim == 2:
            acts = np.asarray(self.rng.integers(self.n_actions, size=obs.shape[0]), np.int64)
            return acts, None
        return np.asarray(self.rng.integers(self.n_actions), dtype=np.int64), None


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100.0 * x:.1f}"


def _metric_lines(res: EvaluationResult) -> list[str]:
    lines = [
        f"  success rate     {_pct(res.success_rate)} %",
        f"  collision rate   {_pct(res.collision_rate)} %",
        f"  mean reach time  {res.mean_reach_time:.2f} steps "
        f"(failures count T + 1 = {res.horizon + 1})",
    ]
    if res.success_reach_time_mean is not None:
        lines.append(f"  reach time of successes  {res.success_reach_time_mean:.2f} steps (mean)")
    stable = "not measured" if res.stable_rate is None else f"{_pct(res.stable_rate)} %"
    lines.append(f"  stable rate      {stable}")
    return lines


# --------------------------------------------------------------------------- commands


@click.group(
    cls=_Main,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.version_option(
    __version__, "--version", prog_name="spt-dgpq", message="%(prog)s %(version)s"
)
def main() -> None:
    """SPT-DGPQ: safe and PAC time-optimal reach-avoid control with Delayed GP Q-learning.

    Typical use: `spt-dgpq train --out runs/motor`, then `spt-dgpq evaluate runs/motor`.
    `spt-dgpq demo` runs everything on a small default.
    """


@main.command()
@click.option("--env", "env_id", default=DEFAULT_ENV, show_default=True, help="Env id.")
@click.option(
    "--steps",
    type=click.IntRange(min=0),
    default=40_000,
    show_default=True,
    help="Environment steps.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Run directory [default: runs/<env>__spt-dgpq__<reward>__seed<k>__<time>].",
)
@click.option("--reward", type=click.Choice(REWARDS), default="spt", show_default=True)
@click.option(
    "--set",
    "settings",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a learner setting (a DGPQConfig field; VALUE is JSON or a string). "
    "With the spt reward, gamma also sets the reward's gamma (Eq. 8 must use the same).",
)
@click.option("--env-kwargs", metavar="JSON", default=None, help="JSON object for gym.make.")
@click.option(
    "--progress/--no-progress",
    default=None,
    help="Progress bar [default: when stderr is a terminal].",
)
@click.option(
    "--log-interval",
    type=click.IntRange(min=1),
    default=1000,
    show_default=True,
    help="Steps between progress.csv rows.",
)
@click.option(
    "--checkpoint-every",
    type=click.IntRange(min=1),
    default=None,
    metavar="N",
    help="Write RUN_DIR/checkpoint.zip (atomically) at the first episode end after every N "
    "steps, so that --resume can continue the run.",
)
@click.option(
    "--resume",
    "resume_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    metavar="RUN_DIR",
    help="Continue an interrupted run from RUN_DIR/checkpoint.zip to its total steps (the "
    "settings come from RUN_DIR/config.json; --steps may raise the total). The result equals "
    "the uninterrupted run's.",
)
def train(
    env_id: str,
    steps: int,
    seed: int,
    out: Path | None,
    reward: str,
    settings: tuple[str, ...],
    env_kwargs: str | None,
    progress: bool | None,
    log_interval: int,
    checkpoint_every: int | None = None,
    resume_dir: Path | None = None,
) -> None:
    """Train SPT-DGPQ and write a run directory.

    The directory gets model.zip, config.json, versions.json, progress.csv and
    train_stats.json (and checkpoint.zip with --checkpoint-every).
    """
    if resume_dir is not None:
        _resume_training(resume_dir, steps, checkpoint_every, progress)
        return
    overrides = parse_overrides(settings)
    kwargs = parse_env_kwargs(env_kwargs)
    if reward == "spt" and "gamma" in overrides:
        rk = kwargs.get("reward_kwargs")
        if rk is None or isinstance(rk, dict):
            rk = dict(rk or {})
            rk.setdefault("gamma", overrides["gamma"])
            kwargs["reward_kwargs"] = rk
    env = make_env(env_id, reward, kwargs)
    agent = _build_agent(env, seed, overrides)
    run_dir = make_run_dir(out, env_id, "spt-dgpq", reward, seed)
    if (run_dir / _MODEL_FILE).exists():
        click.echo(f"note: overwriting the run in {run_dir}", err=True)
    for stale in (_MODEL_FILE, _STATS_FILE, _CHECKPOINT_FILE):
        # a fresh run: files of an earlier run here must not be mistaken for this one's
        (run_dir / stale).unlink(missing_ok=True)
    settings_dict = env_settings(env)
    config: dict[str, Any] = {
        "command": "train",
        "algo": "spt-dgpq",
        "env_id": env_id,
        "reward": reward,
        "env_kwargs": kwargs,
        "seed": seed,
        "steps": steps,
        "log_interval": log_interval,
        "checkpoint_every": checkpoint_every,
        "overrides": overrides,
        "learner": {
            "config": asdict(agent.config),
            "resolved": agent.resolved_settings(),
        },
        "env": settings_dict,
        "eval_seed_default": EVAL_SEED_OFFSET + seed,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "spt_dgpq_version": __version__,
    }
    write_run_metadata(run_dir, config)
    show_bar = sys.stderr.isatty() if progress is None else progress
    agent.learn(
        steps,
        progress_bar=show_bar,
        log_dir=run_dir,
        log_interval=log_interval,
        checkpoint_every=checkpoint_every,
        checkpoint_path=None if checkpoint_every is None else run_dir / _CHECKPOINT_FILE,
    )
    _finish_training(agent, env, run_dir, env_id, reward, seed, steps)


def _finish_training(
    agent: Any,
    env: gym.Env[Any, Any],
    run_dir: Path,
    env_id: str,
    reward: str,
    seed: int,
    steps: int,
) -> None:
    """Save the model and the statistics of a finished training and print the summary."""
    model = agent.save(run_dir / _MODEL_FILE)
    stats = agent.get_stats()
    atomic_write_json(run_dir / _STATS_FILE, stats)
    env.close()
    wall = float(stats["time/wall_s"])
    rate = f"{steps / wall:.0f} steps/s" if wall > 0 else "n/a steps/s"
    click.echo(f"trained SPT-DGPQ on {env_id} (reward {reward}, seed {seed})")
    click.echo(f"  steps       {stats['time/timesteps']} in {wall:.2f} s ({rate})")
    click.echo(
        f"  episodes    {stats['time/episodes']} ({stats['rollout/successes']} reached, "
        f"{stats['safety/collisions']} collisions)"
    )
    faults = (int(agent.stats.non_finite), int(agent.stats.out_of_bounds))
    if any(faults):
        click.echo(
            f"  dynamics    {faults[0]} episodes ended on NaN/inf states, {faults[1]} left the "
            "state bounds (training continued)"
        )
    click.echo(
        f"  table size  {stats['train/table_size']} points "
        f"({stats['train/successful_updates']} successful updates)"
    )
    click.echo(f"  model       {model}")
    click.echo(f"next: spt-dgpq evaluate {run_dir}")


def _resume_training(
    run_dir: Path, steps: int, checkpoint_every: int | None, progress: bool | None
) -> None:
    """``train --resume RUN_DIR``: continue from the checkpoint (or restart) to the total."""
    from click.core import ParameterSource

    from spt_dgpq.agent import SPTDGPQ
    from spt_dgpq.experiment import trim_progress

    ctx = click.get_current_context()
    for name, flag in (
        ("env_id", "--env"),
        ("seed", "--seed"),
        ("out", "--out"),
        ("reward", "--reward"),
        ("settings", "--set"),
        ("env_kwargs", "--env-kwargs"),
        ("log_interval", "--log-interval"),
    ):
        if ctx.get_parameter_source(name) not in (ParameterSource.DEFAULT, None):
            raise ConfigError(
                f"{flag}: cannot be combined with --resume (the run's config.json fixes it); "
                "drop the option or start a new run"
            )
    cfg = read_run_config(run_dir)
    env_id, reward = cfg.get("env_id"), cfg.get("reward", "spt")
    kwargs, seed = cfg.get("env_kwargs") or {}, cfg.get("seed", 0)
    overrides = cfg.get("overrides") or {}
    log_interval = cfg.get("log_interval", 1000)
    total = cfg.get("steps")
    if (
        not isinstance(env_id, str)
        or not isinstance(reward, str)
        or not isinstance(kwargs, dict)
        or not isinstance(overrides, dict)
        or any(
            isinstance(v, bool) or not isinstance(v, int) or v < 0
            for v in (seed, log_interval, total)
        )
    ):
        raise ConfigError(
            f"RUN_DIR: {run_dir}/config.json lacks valid env_id, reward, env_kwargs, seed, "
            "steps or overrides; it was not written by `spt-dgpq train`"
        )
    assert isinstance(total, int) and isinstance(seed, int) and isinstance(log_interval, int)
    every = cfg.get("checkpoint_every")
    if ctx.get_parameter_source("steps") not in (ParameterSource.DEFAULT, None):
        total = steps
    if checkpoint_every is not None:
        every = checkpoint_every
    if every is not None and (isinstance(every, bool) or not isinstance(every, int) or every < 1):
        raise ConfigError(f"RUN_DIR: {run_dir}/config.json has an invalid checkpoint_every")
    env = make_env(env_id, reward, kwargs)
    model_path = run_dir / _MODEL_FILE
    if model_path.is_file():
        done = SPTDGPQ.load(model_path, env=env)
        if done.num_timesteps >= total:
            env.close()
            click.echo(
                f"{run_dir} is complete ({done.num_timesteps} of {total} steps); nothing to do"
            )
            return
    ckpt = run_dir / _CHECKPOINT_FILE
    if ckpt.is_file():
        agent = SPTDGPQ.load_checkpoint(ckpt, env=env)
        if agent.num_timesteps > total:
            raise ConfigError(
                f"--steps: the checkpoint is at step {agent.num_timesteps}, beyond the requested "
                f"total {total}; pass a larger --steps"
            )
        start = agent.num_timesteps
        trim_progress(run_dir / "progress.csv", start)
        click.echo(f"resuming {run_dir} from the checkpoint at step {start} of {total}")
    else:
        agent = _build_agent(env, seed, overrides)
        start = 0
        click.echo(f"no checkpoint in {run_dir}; training from the start ({total} steps)")
    if cfg.get("steps") != total or cfg.get("checkpoint_every") != every:
        cfg.update({"steps": total, "checkpoint_every": every})
        write_run_metadata(run_dir, cfg)
    show_bar = sys.stderr.isatty() if progress is None else progress
    agent.learn(
        total - start,
        progress_bar=show_bar,
        log_dir=run_dir,
        log_interval=log_interval,
        reset_num_timesteps=start == 0,
        checkpoint_every=every,
        checkpoint_path=None if every is None else ckpt,
    )
    _finish_training(agent, env, run_dir, env_id, reward, seed, total)


@main.command()
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--episodes", type=click.IntRange(min=1), default=1000, show_default=True)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=None,
    help=f"Evaluation seed [default: {EVAL_SEED_OFFSET:_} + the training seed, disjoint "
    "from training seeds].",
)
@click.option(
    "--stability/--no-stability",
    default=None,
    help="Also measure the stable rate [default: only for the inverted pendulum].",
)
@click.option(
    "--deploy",
    type=click.Choice(["lower", "optimistic"]),
    default=None,
    help="Policy to evaluate: the lower envelope of demonstrated returns or the optimistic "
    "DGPQ table (the paper's output) [default: the model's setting].",
)
def evaluate(
    run_dir: Path, episodes: int, seed: int | None, stability: bool | None, deploy: str | None
) -> None:
    """Evaluate the model of RUN_DIR (written by `spt-dgpq train`).

    Writes RUN_DIR/eval/metrics.json and RUN_DIR/eval/episodes.csv (with --deploy,
    RUN_DIR/eval-<deploy>/).
    """
    from spt_dgpq.agent import SPTDGPQ
    from spt_dgpq.evaluation import evaluate as run_evaluation

    cfg = read_run_config(run_dir)
    env_id = cfg.get("env_id")
    if not isinstance(env_id, str):
        raise ConfigError(f"RUN_DIR: {run_dir}/config.json has no env_id; re-run spt-dgpq train")
    reward = cfg.get("reward", "spt")
    kwargs = cfg.get("env_kwargs") or {}
    if not isinstance(kwargs, dict) or not isinstance(reward, str):
        raise ConfigError(f"RUN_DIR: {run_dir}/config.json has invalid env_kwargs or reward")
    train_seed = cfg.get("seed", 0)
    if seed is None:
        seed = EVAL_SEED_OFFSET + (train_seed if isinstance(train_seed, int) else 0)
    model_path = run_dir / _MODEL_FILE
    if not model_path.is_file():
        raise ConfigError(
            f"RUN_DIR: no {_MODEL_FILE} in {run_dir}; the training did not finish, re-run it"
        )
    env = make_env(env_id, reward, kwargs)
    agent = SPTDGPQ.load(model_path, env=env)
    out_dir = run_dir / _EVAL_DIR
    if deploy is not None:
        agent.config = replace(agent.config, deploy=deploy)  # type: ignore[arg-type]
        out_dir = run_dir / f"{_EVAL_DIR}-{deploy}"
    res = run_evaluation(agent, env, n_episodes=episodes, seed=seed, stability=stability)
    metrics = res.summary()
    metrics.update(
        {"env_id": env_id, "seed": seed, "model": str(model_path), "deploy": agent.config.deploy}
    )
    atomic_write_json(out_dir / "metrics.json", metrics)
    res.save_records(out_dir / "episodes.csv")
    env.close()
    click.echo(f"evaluated {model_path} on {env_id}: {res.n_episodes} episodes, seed {seed}")
    for line in _metric_lines(res):
        click.echo(line)
    click.echo(f"wrote {out_dir / 'metrics.json'} and {out_dir / 'episodes.csv'}")


@main.command(short_help="The Eq. 8 and Lemma 1 bounds on r_max and eps_rec (Eq. 12).")
@click.option(
    "--eps",
    type=click.FloatRange(min=0.0),
    default=0.1,
    show_default=True,
    help="PAC value error (reward units).",
)
@click.option("--gamma", type=float, default=0.95, show_default=True, help="Discount factor.")
@click.option("--horizon", "-T", type=int, default=100, show_default=True, help="T (steps).")
@click.option(
    "--d-max", type=float, default=10.0, show_default=True, help="Largest distance to target."
)
@click.option(
    "--r-max", type=float, default=None, help="Terminal reward; enables eps_rec (Eq. 12)."
)
@click.option("--json", "as_json", is_flag=True, help="Print the numbers as JSON.")
def bound(
    eps: float, gamma: float, horizon: int, d_max: float, r_max: float | None, as_json: bool
) -> None:
    """The paper's PAC bounds: Eq. 8, the Lemma 1 bound and eps_rec (Eq. 12).

    Defaults are the paper's worked example (section V-A).
    """
    from spt_dgpq.bounds import eps_rec_report, r_max_lower_bound, r_max_monotonicity_bound

    lower = r_max_lower_bound(d_max, gamma, horizon)
    mono = r_max_monotonicity_bound(d_max, gamma, horizon)
    out: dict[str, Any] = {
        "eps": eps,
        "gamma": gamma,
        "horizon": horizon,
        "d_max": d_max,
        "r_max": r_max,
        "r_max_lower_bound": lower,
        "r_max_monotonicity_bound": mono,
    }
    report = None if r_max is None else eps_rec_report(eps, gamma, horizon, d_max, r_max)
    if report is not None:
        out.update(
            {
                "eps_rec": None if report.vacuous else report.eps_rec,
                "vacuous": report.vacuous,
                "reason": report.reason,
            }
        )
    if as_json:
        finite = {
            k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in out.items()
        }
        click.echo(json.dumps(finite, indent=2))
        return

    def big(x: float) -> str:
        return "inf" if math.isinf(x) else (f"{x:.1f}" if abs(x) < 1e12 else f"{x:.6g}")

    click.echo(f"gamma = {gamma:g}, T = {horizon}, d_max = {d_max:g}, eps = {eps:g}")
    click.echo(f"Eq. 8 lower bound on r_max:       r_max >= {big(lower)}")
    click.echo(
        f"Lemma 1 monotonicity bound:       r_max >= {big(mono)} "
        "(earlier reaching is never worth less)"
    )
    if report is None:
        click.echo("eps_rec (Lemma 2, Eq. 12):        pass --r-max to evaluate it")
        return
    if report.vacuous:
        click.echo(f"eps_rec (Lemma 2, Eq. 12):        vacuous (inf) at r_max = {r_max:g}")
        click.echo(f"  reason: {report.reason}")
        return
    click.echo(
        f"eps_rec (Lemma 2, Eq. 12):        {report.eps_rec:.2f} steps "
        f"({report.eps_rec:.6g}) at r_max = {r_max:g}"
    )
    assert r_max is not None
    if report.eps_rec >= horizon:
        click.echo(f"  note: eps_rec >= T = {horizon}, so the bound says nothing")
    if r_max < lower:
        click.echo(f"  note: r_max = {r_max:g} is below the Eq. 8 bound {big(lower)}")
    if r_max < mono:
        click.echo(
            f"  note: r_max = {r_max:g} is below the Lemma 1 bound {big(mono)}: the "
            "value-optimal policy need not be time-optimal"
        )


def _evaluate_row(
    benchmark: str, policy_name: str, res: EvaluationResult, seconds: float
) -> dict[str, Any]:
    return {
        "benchmark": benchmark,
        "policy": policy_name,
        "success_rate": res.success_rate,
        "collision_rate": res.collision_rate,
        "mean_reach_time": res.mean_reach_time,
        "stable_rate": res.stable_rate,
        "seconds": round(seconds, 3),
        "metrics": res.summary(),
    }


def _markdown_table(rows: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| benchmark | policy | success % | collision % | mean reach time | stable % |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['benchmark']} | {r['policy']} | {_pct(r['success_rate'])} | "
            f"{_pct(r['collision_rate'])} | {r['mean_reach_time']:.2f} | "
            f"{_pct(r['stable_rate'])} |"
        )
    return lines


@main.command(short_help="Random policy vs. a short SPT-DGPQ run on the 3 benchmarks.")
@click.option(
    "--steps",
    type=click.IntRange(min=0),
    default=4000,
    show_default=True,
    help="SPT-DGPQ training steps per benchmark.",
)
@click.option(
    "--episodes",
    type=click.IntRange(min=1),
    default=100,
    show_default=True,
    help="Evaluation episodes per policy.",
)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/demo"),
    show_default=True,
)
def demo(steps: int, episodes: int, seed: int, out: Path) -> None:
    """The main job on a small default: random policy vs. a short SPT-DGPQ training.

    For each benchmark: print its settings, evaluate a uniformly random policy and an
    SPT-DGPQ agent trained for --steps steps on --episodes episodes (seed 1_000_000 + --seed),
    print a Markdown table and write results.json into --out.
    """
    from spt_dgpq.agent import SPTDGPQ
    from spt_dgpq.envs import BENCHMARK_IDS
    from spt_dgpq.evaluation import evaluate as run_evaluation

    eval_seed = EVAL_SEED_OFFSET + seed
    out_dir = make_run_dir(out, DEFAULT_ENV)
    rows: list[dict[str, Any]] = []
    all_settings: dict[str, Any] = {}
    t_start = time.perf_counter()
    for env_id in BENCHMARK_IDS:
        name = env_id.split("/")[-1]
        env = make_env(env_id)
        s = env_settings(env)
        all_settings[env_id] = s
        for line in _settings_lines(env_id, s):
            click.echo(line)
        eval_env = make_env(env_id)
        t0 = time.perf_counter()
        rnd = UniformRandomPolicy(s["n_actions"], seed)
        res = run_evaluation(rnd, eval_env, n_episodes=episodes, seed=eval_seed)
        rows.append(_evaluate_row(name, "random", res, time.perf_counter() - t0))
        t0 = time.perf_counter()
        agent = SPTDGPQ(env, seed=seed).learn(steps)
        res = run_evaluation(agent, eval_env, n_episodes=episodes, seed=eval_seed)
        row = _evaluate_row(name, f"spt-dgpq ({steps} steps)", res, time.perf_counter() - t0)
        row["train_stats"] = agent.get_stats()
        rows.append(row)
        env.close()
        eval_env.close()
        click.echo(
            f"  random: {_pct(rows[-2]['success_rate'])} % reached; spt-dgpq: "
            f"{_pct(rows[-1]['success_rate'])} % reached"
        )
    click.echo("")
    for line in _markdown_table(rows):
        click.echo(line)
    elapsed = time.perf_counter() - t_start
    config = {
        "command": "demo",
        "steps": steps,
        "episodes": episodes,
        "seed": seed,
        "eval_seed": eval_seed,
        "benchmarks": list(BENCHMARK_IDS),
        "spt_dgpq_version": __version__,
    }
    write_run_metadata(out_dir, config)
    results = {**config, "settings": all_settings, "results": rows, "seconds": round(elapsed, 3)}
    atomic_write_json(out_dir / "results.json", results)
    click.echo("")
    click.echo(f"wrote {out_dir / 'results.json'} ({elapsed:.1f} s)")


def _sweep_echo(line: str) -> None:
    click.echo(line, err=line.startswith("retry") or "FAILED" in line)


@main.command(short_help="Run a sweep spec (grid/random x seeds) on a process pool or Ray.")
@click.argument("spec", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--jobs",
    "-j",
    type=click.IntRange(min=1),
    default=None,
    help="Concurrent runs [default: the CPU count (local), the Ray cluster's CPUs (ray)].",
)
@click.option(
    "--backend",
    type=click.Choice(["local", "ray"]),
    default="local",
    show_default=True,
    help="local: a process pool; ray: Ray tasks (pip install 'spt-dgpq[ray]').",
)
@click.option(
    "--address",
    default=None,
    metavar="ADDR",
    help="Ray cluster address (--backend ray) [default: start a local Ray on loopback].",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Sweep directory [default: runs/sweep__<name>]; re-run the same command to resume.",
)
@click.option(
    "--max-retries",
    type=click.IntRange(min=0),
    default=2,
    show_default=True,
    help="Retries of a run whose worker failed or died.",
)
def sweep(
    spec: Path,
    jobs: int | None,
    backend: str,
    address: str | None,
    out: Path | None,
    max_retries: int,
) -> None:
    """Run every point x seed of the sweep SPEC (.toml, .yaml or .json) and tabulate them.

    Each run writes OUT/runs/<name>/ (config.json, model.zip, metrics.json, episodes.csv);
    finished runs are never redone. At the end OUT gets results.csv, summary.csv and
    summary.md (aggregated over seeds) and sweep_report.json. See spt_dgpq.sweep for the
    spec format.
    """
    from spt_dgpq.sweep import load_spec, run_sweep

    if address is not None and backend != "ray":
        raise ConfigError("--address: only used with --backend ray")
    parsed = load_spec(spec)
    res = run_sweep(
        parsed,
        out,
        backend=backend,
        jobs=jobs,
        address=address,
        max_retries=max_retries,
        echo=_sweep_echo,
    )
    click.echo("")
    click.echo(res.files["summary.md"].read_text(encoding="utf-8").rstrip())
    click.echo("")
    click.echo(
        f"{res.n_runs} runs ({res.n_skipped} already finished, {res.n_ran} run now) in "
        f"{res.wall_time:.1f} s on {res.backend} with {res.jobs} jobs"
    )
    names = ", ".join(str(res.files[k]) for k in ("results.csv", "summary.csv", "summary.md"))
    click.echo(f"wrote {names}")
    if res.failed:
        shown = ", ".join(f["run"] for f in res.failed[:3])
        more = f" and {len(res.failed) - 3} more" if len(res.failed) > 3 else ""
        _fail(
            f"{len(res.failed)} of {res.n_runs} runs failed after {max_retries} retries "
            f"({shown}{more}); see {res.files['sweep_report.json']}; re-run the same command "
            "to retry them",
            1,
        )


@main.command()
@click.option("--json", "as_json", is_flag=True, help="Print the settings as JSON.")
def envs(as_json: bool) -> None:
    """List the registered benchmark ids with their default settings."""
    import gymnasium as gym

    from spt_dgpq.envs import BENCHMARK_IDS

    ids = list(BENCHMARK_IDS)
    ids += sorted(k for k in gym.registry if k.startswith("spt_dgpq/") and k not in ids)
    table: dict[str, Any] = {}
    for env_id in ids:
        try:
            env = make_env(env_id)
        except ConfigError as exc:
            if env_id in BENCHMARK_IDS:
                raise
            click.echo(f"note: skipping {env_id} ({_one_line(exc)})", err=True)
            continue
        table[env_id] = env_settings(env)
        env.close()
    if as_json:
        click.echo(json.dumps(table, indent=2))
        return
    for env_id, s in table.items():
        for line in _settings_lines(env_id, s):
            click.echo(line)


def _split_list(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    return items


@main.command(short_help="Reproduce the paper's Table II (+ a DQN peer) with figures.")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Output directory; re-running with it resumes [default: runs/reproduce, or "
    "runs/reproduce-quick with --quick].",
)
@click.option(
    "--seeds", type=click.IntRange(min=1), default=None, help="Training seeds [default: 5; 2]."
)
@click.option(
    "--steps",
    type=click.IntRange(min=1),
    default=None,
    help="Training steps per run [default: 40000; 3000].",
)
@click.option(
    "--episodes",
    type=click.IntRange(min=1),
    default=None,
    help="Held-out evaluation episodes per run [default: 1000; 100].",
)
@click.option(
    "--jobs", type=click.IntRange(min=1), default=2, show_default=True, help="Worker processes."
)
@click.option(
    "--quick",
    is_flag=True,
    help="Small smoke version (2 seeds, 3000 steps, 100 episodes; explicit options win).",
)
@click.option(
    "--methods",
    default=None,
    metavar="LIST",
    help="Comma-separated subset of spt-dgpq,phi-reward,d-reward,dqn [default: all; dqn only "
    "if the [peers] extra is installed].",
)
@click.option(
    "--benchmarks",
    default=None,
    metavar="LIST",
    help="Comma-separated benchmark ids or short names (motor, pitch, pendulum) [default: all].",
)
@click.option(
    "--seed", type=click.IntRange(min=0), default=0, show_default=True, help="First seed."
)
@click.option(
    "--progress/--no-progress",
    default=None,
    help="Progress bar over finished runs [default: a bar on a terminal, otherwise one log "
    "line per finished run].",
)
def reproduce(
    out: Path | None,
    seeds: int | None,
    steps: int | None,
    episodes: int | None,
    jobs: int,
    quick: bool,
    methods: str | None,
    benchmarks: str | None,
    seed: int,
    progress: bool | None,
) -> None:
    """Train and evaluate every method on every benchmark and print Table II.

    Writes OUT/table2.md, table2.csv, results.json, config.json, figures/ and one run
    directory per benchmark, method and seed; finished runs are skipped on a re-run.
    """
    from spt_dgpq.envs import BENCHMARK_IDS
    from spt_dgpq.reproduce import ReproduceConfig, run_reproduction

    bench = _split_list(benchmarks)
    config = ReproduceConfig(
        benchmarks=BENCHMARK_IDS if bench is None else bench,
        methods=_split_list(methods),
        seeds=seeds,
        steps=steps,
        eval_episodes=episodes,
        seed=seed,
        jobs=jobs,
        quick=quick,
    )
    out_dir = (
        out if out is not None else Path("runs/reproduce-quick" if quick else "runs/reproduce")
    )
    click.echo(
        f"reproducing Table II into {out_dir}: {len(config.benchmarks)} benchmark(s), "
        f"{config.seeds} seed(s) x {config.steps} steps, {config.eval_episodes} evaluation "
        f"episodes per run, {jobs} job(s)",
        err=True,
    )
    result = run_reproduction(
        config, out_dir, progress=progress, echo=lambda line: click.echo(line, err=True)
    )
    click.echo(result["table_md"])
    trained, skipped = len(result["trained"]), len(result["skipped"])
    click.echo(
        f"wrote {result['out_dir'] / 'table2.md'}, table2.csv, results.json, config.json and "
        f"figures/ ({result['wall_time_s']:.1f} s; {trained} run(s) trained, {skipped} "
        "finished run(s) reused)"
    )


@main.command("case-study", short_help="Learned vs exact optimal reach times (paper VI-F).")
@click.option(
    "--out",
    type=click.Path(path_type=Path),
    default=Path("runs/case-study"),
    show_default=True,
    help="Output directory.",
)
@click.option(
    "--settings",
    default="case-study,dc-motor,aircraft-pitch",
    show_default=True,
    help="Comma-separated: case-study (DC motor, {-2,-1,1,2}, T=30), dc-motor, aircraft-pitch.",
)
@click.option("--steps", type=int, default=40_000, show_default=True)
@click.option("--starts", type=int, default=500, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--epsilon", type=float, default=0.05, show_default=True)
@click.option("--delta", type=float, default=0.05, show_default=True)
@click.option(
    "--r-max-rule", type=click.Choice(["lemma1", "eq8"]), default="lemma1", show_default=True
)
@click.option("--jobs", type=int, default=1, show_default=True, help="Oracle processes.")
def case_study(
    out: Path,
    settings: str,
    steps: int,
    starts: int,
    seed: int,
    epsilon: float,
    delta: float,
    r_max_rule: str,
    jobs: int,
) -> None:
    """Train SPT-DGPQ, compute exact optimal times for many starts and report the gaps."""
    from spt_dgpq.casestudy import CaseStudyConfig, run_case_study, summary_markdown

    names = tuple(x.strip() for x in settings.split(",") if x.strip())
    cfg = CaseStudyConfig(
        settings=names,
        steps=steps,
        starts=starts,
        seed=seed,
        epsilon=epsilon,
        delta=delta,
        r_max_rule=r_max_rule,
        jobs=jobs,
    )
    res = run_case_study(cfg, out)
    click.echo(summary_markdown(res["settings"]), nl=False)
    click.echo(f"wrote {out}")


if __name__ == "__main__":
    main()
