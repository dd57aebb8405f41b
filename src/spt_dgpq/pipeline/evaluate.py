"""Evaluate a finished run's saved model again (``spt-dgpq evaluate``): :func:`evaluate_run`.

The run directory must be ours (its marker) and hold this run's model (checked against the
run's identity, so a model copied in from elsewhere is refused); the evaluation is written
under the directory's writer lock into ``RUN_DIR/eval/`` (``RUN_DIR/eval-<deploy>/`` for
another deploy rule), never through a symbolic link. The held-out starts are those of the
run's own evaluation (:func:`~spt_dgpq.pipeline.rundir.held_out_starts`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from spt_dgpq._errors import ConfigError
from spt_dgpq._io import atomic_write_json, real_dir
from spt_dgpq.analysis.evaluation import EvaluationResult, check_episode_memory, evaluate
from spt_dgpq.analysis.taskplots import FIGURES_DIR, draw_evaluation_figures
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.learner.common.base import BaseLearner
from spt_dgpq.learner.registry import learner_spec, learners
from spt_dgpq.pipeline.config import ExperimentConfig
from spt_dgpq.pipeline.experiment import config_from_record
from spt_dgpq.pipeline.identity import check_run_identity
from spt_dgpq.pipeline.lock import writer_lock
from spt_dgpq.pipeline.rundir import (
    EPISODES_FILE,
    EVAL_DIR,
    METRICS_FILE,
    MODEL_FILE,
    claim_dir,
    eval_seed,
    held_out_starts,
    read_run_config,
)

__all__ = ["RunEvaluation", "evaluate_run", "load_run_model"]


@dataclass(frozen=True)
class RunEvaluation:
    """What :func:`evaluate_run` did.

    Attributes:
        result: The evaluation.
        config: The run's experiment.
        model_path: The model evaluated.
        seed: The evaluation seed.
        out_dir: Where ``metrics.json`` and ``episodes.csv`` were written.
        figures: The figure files written (``plots``).
    """

    result: EvaluationResult
    config: ExperimentConfig
    model_path: Path
    seed: int
    out_dir: Path
    figures: list[Path]


def _saved_model(run_dir: Path, cfg: ExperimentConfig) -> tuple[Path, type[BaseLearner]]:
    """The run's model file and its learner's class, checked (one-line errors)."""
    model_path = run_dir / MODEL_FILE
    if model_path.is_symlink():
        raise ConfigError(f"RUN_DIR: {model_path} is a symbolic link; links are never followed")
    if not model_path.is_file():
        raise ConfigError(
            f"RUN_DIR: no {MODEL_FILE} in {run_dir}; the training did not finish, re-run it"
        )
    learner_cls = learner_spec(cfg.resolved_algo).cls
    if learner_cls is None:
        names = ", ".join(s.label for s in learners() if s.cls is not None)
        raise ConfigError(
            f"RUN_DIR: {run_dir} is a {cfg.algo} run (a peer, whose model is not read back); "
            f"evaluate reads the runs of {names}"
        )
    return model_path, learner_cls


def load_run_model(
    path: Path,
    learner_cls: type[BaseLearner],
    env: Any,
    reference: BaseLearner | None,
    cfg: ExperimentConfig,
    run_id: Any,
) -> BaseLearner:
    """The model at ``path`` on ``env``, checked to be this run's (not one copied in).

    Raises:
        ConfigError: Another run's model, or a ``config.json`` edited since it was saved.
    """
    agent = learner_cls.load(path, env=env)
    if reference is not None:
        reference.experiment = cfg.to_dict()
        check_run_identity(agent, reference, run_id, path)
    return agent


def _checked_agent(
    run_dir: Path,
    stored: dict[str, Any],
    cfg: ExperimentConfig,
    env: Any,
    reference: BaseLearner | None,
    model: tuple[Path, type[BaseLearner]],
    deploy: str | None,
) -> tuple[BaseLearner, Path]:
    """The run's model on ``env``, checked to be this run's, and the folder to write to.

    Raises:
        ConfigError: Another run's model, an edited ``config.json``, or a ``deploy`` the
            learner has no setting for.
    """
    model_path, learner_cls = model
    agent = load_run_model(model_path, learner_cls, env, reference, cfg, stored.get("run_id"))
    out_dir = run_dir / EVAL_DIR
    if deploy is not None:
        if "deploy" not in {f.name for f in fields(agent.config)}:
            raise ConfigError(f"--deploy: {learner_cls.label} has no deploy setting")
        agent.config = replace(agent.config, deploy=deploy)
        out_dir = run_dir / f"{EVAL_DIR}-{deploy}"
    real_dir(out_dir)  # never through a link planted as eval/
    return agent, out_dir


def evaluate_run(
    run_dir: Path,
    episodes: int = 1000,
    seed: int | None = None,
    stability: bool | None = None,
    deploy: str | None = None,
    plots: bool = False,
    check_config: Callable[[ExperimentConfig], None] | None = None,
) -> RunEvaluation:
    """Evaluate the model of ``run_dir`` on its held-out starts and write the evaluation.

    Args:
        run_dir: A run directory written by ``spt-dgpq train`` (:func:`run_experiment`).
        episodes: Held-out episodes.
        seed: Evaluation seed (``None``: the run's, ``1_000_000 + seed``).
        stability: Also measure the stable rate (``None``: only for the inverted pendulum).
        deploy: Evaluate another deploy rule of the learner (its ``deploy`` setting);
            written to ``eval-<deploy>/``.
        plots: Also draw the state-space figures into ``eval/figures/``.
        check_config: Called with the run's experiment before anything is built (the CLI
            checks a task file there).

    Returns:
        A :class:`RunEvaluation`.

    Raises:
        ConfigError: Not a run of ours, no (or a linked) model, a peer's run, another run's
            model, a ``config.json`` edited since the model was trained, a ``deploy`` the
            learner has no setting for, or more ``episodes`` than fit in memory
            (:func:`~spt_dgpq.analysis.evaluation.check_episode_memory`; one line each).
    """
    stored = read_run_config(run_dir)
    cfg = config_from_record(stored)
    if check_config is not None:
        check_config(cfg)
    seed = eval_seed(cfg.seed) if seed is None else seed
    model = _saved_model(run_dir, cfg)
    env, reference = cfg.build()
    try:
        inner = env.unwrapped
        assert isinstance(inner, ReachAvoidEnv)
        check_episode_memory(episodes, inner.task.dim, "--episodes")  # before anything is done
        claim_dir(run_dir, "RUN_DIR")
        agent, out_dir = _checked_agent(run_dir, stored, cfg, env, reference, model, deploy)
        model_path = model[0]
        starts = held_out_starts(inner.task, seed, episodes, "--episodes")
        with writer_lock(run_dir, "spt-dgpq evaluate", "RUN_DIR"):
            res = evaluate(agent, env, seed=seed, stability=stability, starts=starts)
            metrics: dict[str, Any] = res.summary()
            metrics.update(
                {
                    "env_id": cfg.env_id,
                    "seed": seed,
                    "model": str(model_path),
                    "deploy": getattr(agent.config, "deploy", None),
                }
            )
            atomic_write_json(out_dir / METRICS_FILE, metrics)
            res.save_records(out_dir / EPISODES_FILE)
            figures: list[Path] = []
            if plots:  # named by the run's learner (SPT-CPACE: state_space_spt-cpace, ...)
                label = model[1].label + (f", deploy {deploy}" if deploy is not None else "")
                figures = draw_evaluation_figures(
                    env, agent, starts, out_dir / FIGURES_DIR, label=label
                )
    finally:
        env.close()
    return RunEvaluation(res, cfg, model_path, seed, out_dir, figures)
