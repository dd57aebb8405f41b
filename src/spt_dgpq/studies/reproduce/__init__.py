"""One-command reproduction of the paper's Table II (section VI), plus SPT-CPACE and a DQN peer.

:func:`run_reproduction` trains every method on every benchmark over several seeds,
evaluates each run on held-out starts and writes one output directory::

    OUT/
      config.json            resolved configuration (+ package versions)
      table2.md, table2.csv  Table II layout: mean ± std over seeds, paper reference rows
      results.json           every run's row and learning curve, the aggregate, the paper
      figures/               learning_curves.{png,svg}, trajectories_<benchmark>.{png,svg},
                             state_space_<benchmark>.{png,svg}
      <benchmark>/<method>/seed<k>/   one run directory (spt_dgpq.pipeline.rundir), with
                                      curve.csv and trajectories.json

Methods (:data:`METHODS`, all run by default): ``spt-cpace`` (the library's default learner,
:class:`~spt_dgpq.learner.cpace.agent.SPTCPace` with the SPT reward and library defaults; not a row
of the paper, listed first as "SPT-CPACE (default)"), the paper's rows ``spt-dgpq`` (DGPQ
with the SPT reward, Eq. 9), ``phi-reward`` (DGPQ with the windowed STL robustness reward)
and ``d-reward`` (DGPQ with the distance heuristic), and ``dqn`` (Stable-Baselines3 DQN with
the SPT reward, optional ``[peers]`` extra; see :mod:`spt_dgpq.learner.dqn.peer`). The
Fig. 2-style trajectory figures and the state-space figures show one row per method of
:data:`~spt_dgpq.studies.reproduce.figures.FIGURE_METHODS` that ran, each named by its label:
the default SPT-CPACE first, the paper's SPT-DGPQ beside it.

Protocol:

* training seed ``k`` of ``seed, seed + 1, ...``; every learner and its env are seeded with it;
* evaluation: ``eval_episodes`` starts drawn from the task's initial set with
  ``numpy.random.default_rng(eval_seed_offset + k)``, the same starts for every method
  (rewards do not change the start distribution or the metrics), evaluated greedily by
  :func:`~spt_dgpq.analysis.evaluation.evaluate` on the method's own training env
  configuration (the pendulum with the stable rate, which runs past the first reach);
* learning curves: every ``steps / curve_points`` steps the greedy policy is evaluated on a
  fixed set of ``curve_episodes`` starts (seed ``2 * eval_seed_offset + k``); that time is
  excluded from the training time;
* training time: wall-clock seconds (``train_time_s``, the table's "Train s") and CPU
  seconds (``train_cpu_s``, in ``results.json`` and ``table2.csv``) of the learner's
  training loop in its own worker process; the CPU time is the fairer number on a loaded
  machine.

Modules: :mod:`~.paper` (the paper's table, methods, titles), :mod:`~.config` (settings and
run specs), :mod:`~.runner` (running and resuming), :mod:`~.report` (tables) and
:mod:`~.figures`. The worker pool (:mod:`spt_dgpq._pool`) uses the ``spawn`` start method, so
a script that calls :func:`run_reproduction` must guard it with
``if __name__ == "__main__":``. Re-running with the same output directory skips finished runs;
results do not depend on ``jobs``.
"""

from __future__ import annotations

from spt_dgpq.analysis.rollouts import rollout_trajectories
from spt_dgpq.pipeline.rundir import EVAL_SEED_OFFSET
from spt_dgpq.studies.reproduce.config import (
    ReproduceConfig,
    RunSpec,
    make_run_specs,
    resolve_methods,
)
from spt_dgpq.studies.reproduce.paper import (
    BENCHMARK_TITLES,
    DEFAULT_METHODS,
    METHODS,
    PAPER_TABLE2,
    MethodInfo,
    resolve_benchmark,
)
from spt_dgpq.studies.reproduce.report import format_table2, summarize
from spt_dgpq.studies.reproduce.runner import run_one, run_reproduction

__all__ = [
    "BENCHMARK_TITLES",
    "DEFAULT_METHODS",
    "EVAL_SEED_OFFSET",
    "METHODS",
    "PAPER_TABLE2",
    "MethodInfo",
    "ReproduceConfig",
    "RunSpec",
    "format_table2",
    "make_run_specs",
    "resolve_benchmark",
    "resolve_methods",
    "rollout_trajectories",
    "run_one",
    "run_reproduction",
    "summarize",
]
