"""The ``spt-dgpq`` command line (click only; every command is a few lines over the library).

Commands: ``train`` (and ``train --resume``), ``evaluate``, ``bound``, ``envs``, ``demo``,
``reproduce``, ``case-study``, ``sweep``, ``oracle``, ``compare`` and ``certify``;
``spt-dgpq --help`` lists them. Wherever a command takes ``--env ID`` it also takes
``--task FILE`` (a task file, ``docs/tasks.md``).

Every user error (:class:`~spt_dgpq.ConfigError`, :class:`~spt_dgpq.SaveFileError`, bad
options) prints one line ``error: <message>`` to stderr and exits with code 2, without a
traceback. Evaluation seeds default to ``1_000_000 + training seed``
(:data:`EVAL_SEED_OFFSET`, :mod:`spt_dgpq.pipeline.rundir`), which keeps them disjoint from
the training seeds ``0..999_999``. No library module imports this package.
"""

from __future__ import annotations

from spt_dgpq.analysis.rollouts import UniformRandomPolicy
from spt_dgpq.cli import _certify, _study, _tasks, _tools, _train
from spt_dgpq.cli._app import main, parse_env_kwargs, parse_overrides
from spt_dgpq.envs.factory import DEFAULT_ENV, REWARDS, env_settings, make_env
from spt_dgpq.pipeline.rundir import EVAL_SEED_OFFSET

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

# imported for their @main.command registrations
_COMMANDS = (_certify, _study, _tasks, _tools, _train)
