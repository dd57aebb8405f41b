"""A statistical certificate of one controller on one task: :func:`certify_policy`.

``N`` starts are drawn i.i.d. from the task's initial distribution
(:meth:`~spt_dgpq.tasks.ReachAvoidTask.sample_initial`) with a generator stream of its own
(:func:`certificate_starts`), each is solved by the exact oracle and rolled out greedily with
the controller. For every slack ``s`` of a grid (``t <= t*``, ``t <= t* + 1``,
``t <= 1.05 t*``, ..., ``t <= T``) the certificate is the one-sided Clopper-Pearson lower
bound, at confidence ``1 - delta``, on the probability that a start of the distribution is
reached safely (no collision) within that slack of its own minimum reach time ``t*``; and the
upper bound on the collision probability.

What counts (conservative):

* a start the oracle *proves infeasible* (no admissible path within ``T``) is excluded from
  the success rows and counted: those rows bound the probability conditional on a feasible
  start;
* a start the oracle could not decide within its node budget (*unproved*) is never
  certified in a row relative to ``t*`` (its ``t*`` is not known); in the ``t <= T`` row,
  which needs no ``t*``, it counts by what the controller did;
* collisions are counted over all ``N`` starts.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from spt_dgpq._checks import FloatArray, finite_real, integer
from spt_dgpq._errors import ConfigError
from spt_dgpq.analysis.evaluation import EpisodeRecord, Policy, check_episode_memory, evaluate
from spt_dgpq.envs.reach_avoid import ReachAvoidEnv
from spt_dgpq.oracle.api import check_start_count
from spt_dgpq.studies.certify.bounds import cp_lower, cp_upper
from spt_dgpq.tasks import ReachAvoidTask

__all__ = [
    "CERTIFY_STREAM",
    "DEFAULT_SLACKS",
    "Certificate",
    "CertifyConfig",
    "Slack",
    "certificate_starts",
    "certify_policy",
    "compute_certificate",
    "parse_slack",
]

#: Spawn key of the certificate's start stream: ``SeedSequence(seed, spawn_key=(CERTIFY_STREAM,))``
#: is independent of every stream a run uses (training ``default_rng(seed)``, evaluation
#: ``default_rng(1_000_000 + seed)``, learning curve ``default_rng(2_000_000 + seed)``).
CERTIFY_STREAM = 0xCE27
#: The default slack grid (``+k``: ``t <= t* + k``; ``xf``: ``t <= f t*``; ``T``: ``t <= T``).
DEFAULT_SLACKS = ("+0", "+1", "+2", "x1.05", "x1.1", "x1.25", "x1.5", "x2", "T")


@dataclass(frozen=True)
class Slack:
    """How much later than the optimum ``t*`` a reach still counts.

    Attributes:
        spec: ``"+k"`` (``t <= t* + k`` steps, ``k >= 0`` an integer), ``"xf"``
            (``t <= f t*``, ``f >= 1``) or ``"T"`` (any reach within the horizon).
        kind: ``"plus"``, ``"times"`` or ``"horizon"``.
        value: ``k`` or ``f`` (``0`` for ``"T"``).
    """

    spec: str
    kind: str
    value: float

    @property
    def label(self) -> str:
        """``"t <= t*"``, ``"t <= t* + 1"``, ``"t <= 1.05 t*"`` or ``"t <= T"``."""
        if self.kind == "horizon":
            return "t <= T"
        if self.kind == "plus":
            return "t <= t*" if self.value == 0 else f"t <= t* + {int(self.value)}"
        return f"t <= {self.value:g} t*"

    def allows(self, t: int, t_star: int) -> bool:
        """Whether a reach at step ``t`` is within this slack of the optimum ``t_star``."""
        if self.kind == "horizon":
            return True
        if self.kind == "plus":
            return t <= t_star + self.value
        return t <= self.value * t_star + 1e-9


def parse_slack(spec: str) -> Slack:
    """A :class:`Slack` from ``"+k"``, ``"xf"`` or ``"T"``.

    Raises:
        ConfigError: Anything else (one line, with the accepted forms).
    """
    text = str(spec).strip()
    hint = "use +k (t <= t* + k), xf (t <= f t*, f >= 1) or T (t <= T)"
    if text == "T":
        return Slack("T", "horizon", 0.0)
    try:
        if text.startswith("+") and text[1:].isdigit():
            return Slack(text, "plus", float(int(text[1:])))
        if text.startswith("x"):
            f = float(text[1:])
            if np.isfinite(f) and f >= 1.0:
                return Slack(text, "times", f)
    except ValueError:
        pass
    raise ConfigError(f"slacks: {spec!r} is not a slack; {hint}")


@dataclass(frozen=True)
class CertifyConfig:
    """Settings of a certificate.

    Attributes:
        n: Starts drawn i.i.d. from the task's initial distribution.
        delta: ``1 - confidence`` of every bound.
        seed: Seed of the start stream (:func:`certificate_starts`); independent of the
            run's training and evaluation seeds whatever its value.
        slacks: The slack grid (see :class:`Slack`).
        max_nodes: The oracle's node budget per start (exhausted: unproved).
        jobs: Oracle worker processes.
        simultaneous: Bonferroni over the rows: each row at ``delta / rows`` (rows: the
            slacks plus the collision bound), so all hold together at ``1 - delta``.
    """

    n: int = 2000
    delta: float = 0.05
    seed: int = 0
    slacks: tuple[str, ...] = DEFAULT_SLACKS
    max_nodes: int = 1_000_000
    jobs: int = 1
    simultaneous: bool = False

    def __post_init__(self) -> None:
        integer(self.n, "n", 1)
        d = finite_real(self.delta, "delta")
        if not 0.0 < d < 1.0:
            raise ConfigError(f"delta: must lie in (0, 1) (got {self.delta!r}); e.g. 0.05")
        integer(self.seed, "seed", 0)
        integer(self.max_nodes, "max_nodes", 1)
        integer(self.jobs, "jobs", 1)
        if not isinstance(self.simultaneous, bool):
            raise ConfigError(f"simultaneous: must be true or false (got {self.simultaneous!r})")
        if isinstance(self.slacks, str) or not self.slacks:
            raise ConfigError("slacks: must be a non-empty list such as ['+0', 'x1.1', 'T']")
        specs = [parse_slack(s).spec for s in self.slacks]
        if len(set(specs)) != len(specs):
            raise ConfigError(f"slacks: each slack once (got {list(self.slacks)})")
        object.__setattr__(self, "slacks", tuple(specs))

    @property
    def row_delta(self) -> float:
        """``delta`` of each row (``delta / (len(slacks) + 1)`` when ``simultaneous``)."""
        return self.delta / (len(self.slacks) + 1) if self.simultaneous else self.delta

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly fields."""
        return {**self.__dict__, "slacks": list(self.slacks)}


def certificate_starts(task: ReachAvoidTask, seed: int, n: int) -> FloatArray:
    """``n`` i.i.d. starts of ``task`` from the certificate's own stream; ``(n, d)``."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(CERTIFY_STREAM,)))
    out: FloatArray = np.asarray(task.sample_initial(rng, n), dtype=np.float64)
    return out.reshape(n, task.dim)


@dataclass(frozen=True)
class Certificate:
    """A certificate (see the module docstring).

    Attributes:
        config: The settings.
        n_starts: Starts drawn.
        n_infeasible: Proved infeasible (excluded from the success rows).
        n_unproved: Undecided by the oracle (never certified relative to ``t*``).
        n_feasible: ``n_starts - n_infeasible``: the success rows' sample size.
        rows: One dict per slack: ``slack``, ``label``, ``certified`` (count), ``n``,
            ``estimate`` (``certified / n``) and ``lower`` (the bound), ``delta``.
        collision: ``count``, ``n`` (all starts), ``estimate`` and ``upper``, ``delta``.
        reached_infeasible: Starts the controller reached although proved infeasible
            (always 0 for a sound oracle; reported if not).
        per_start: One dict per start (oracle status, ``t*``, outcome, reach time).
    """

    config: CertifyConfig
    n_starts: int
    n_infeasible: int
    n_unproved: int
    n_feasible: int
    rows: list[dict[str, Any]]
    collision: dict[str, Any]
    reached_infeasible: int = 0
    per_start: list[dict[str, Any]] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """Everything but the per-start rows (JSON-friendly)."""
        return {
            "config": self.config.to_dict(),
            "n_starts": self.n_starts,
            "n_infeasible": self.n_infeasible,
            "n_unproved": self.n_unproved,
            "n_feasible": self.n_feasible,
            "reached_infeasible": self.reached_infeasible,
            "rows": self.rows,
            "collision": self.collision,
        }


def _start_row(i: int, o: Mapping[str, Any], r: EpisodeRecord) -> dict[str, Any]:
    if o["status"] not in ("proved", "unproved", "infeasible"):
        raise ConfigError(f"oracle row {i}: unknown status {o['status']!r}")
    if "x0" in o:
        x0 = np.array([float(v) for v in str(o["x0"]).split()])
        if x0.shape != (len(r.start),) or not np.allclose(x0, r.start, rtol=0, atol=1e-9):
            raise ConfigError(f"oracle row {i}: solved another start than episode {i} began at")
    return {
        "start": i,
        "x0": " ".join(repr(float(v)) for v in r.start),
        "status": o["status"],
        "optimal": o["optimal"] if o["status"] == "proved" else None,
        "outcome": r.outcome,
        "reach_time": r.reach_time,
    }


def _certified(row: Mapping[str, Any], slack: Slack) -> bool:
    if row["status"] == "infeasible" or row["outcome"] != "success":
        return False
    if slack.kind == "horizon":
        return True
    return row["status"] == "proved" and slack.allows(row["reach_time"], row["optimal"])


def compute_certificate(
    oracle: Sequence[Mapping[str, Any]], records: Sequence[EpisodeRecord], cfg: CertifyConfig
) -> Certificate:
    """The certificate of per-start oracle answers and controller outcomes.

    Args:
        oracle: One oracle row per start (``status`` proved/unproved/infeasible, ``optimal``).
        records: One greedy episode per start, same order.
        cfg: The settings (slacks, ``delta``).

    Returns:
        The :class:`Certificate`.

    Raises:
        ConfigError: Lengths differ, or an oracle row has an unknown status.
    """
    if len(oracle) != len(records) or not records:
        raise ConfigError(f"oracle: {len(oracle)} rows for {len(records)} episodes")
    per = [_start_row(i, o, r) for i, (o, r) in enumerate(zip(oracle, records, strict=True))]
    n_inf = sum(p["status"] == "infeasible" for p in per)
    n_feas = len(per) - n_inf
    d = cfg.row_delta
    rows = []
    for spec in cfg.slacks:
        s = parse_slack(spec)
        k = sum(_certified(p, s) for p in per)
        rows.append(
            {
                "slack": s.spec,
                "label": s.label,
                "certified": k,
                "n": n_feas,
                "estimate": k / n_feas if n_feas else None,
                "lower": cp_lower(k, n_feas, d) if n_feas else None,
                "delta": d,
            }
        )
    k_c = sum(p["outcome"] == "collision" for p in per)
    collision = {
        "count": k_c,
        "n": len(per),
        "estimate": k_c / len(per),
        "upper": cp_upper(k_c, len(per), d),
        "delta": d,
    }
    reached_inf = sum(p["status"] == "infeasible" and p["outcome"] == "success" for p in per)
    n_unp = sum(p["status"] == "unproved" for p in per)
    return Certificate(cfg, len(per), n_inf, n_unp, n_feas, rows, collision, reached_inf, per)


OracleSolver = Callable[[ReachAvoidEnv, FloatArray], list[dict[str, Any]]]


def certify_policy(
    policy: Policy,
    env: Any,
    cfg: CertifyConfig | None = None,
    solve: OracleSolver | None = None,
) -> Certificate:
    """Certify ``policy`` on the task of ``env`` (see the module docstring).

    Args:
        policy: Any controller with SB3-style ``predict(obs, deterministic=True)``.
        env: A (possibly wrapped) :class:`~spt_dgpq.envs.ReachAvoidEnv`.
        cfg: The settings (default :class:`CertifyConfig`).
        solve: ``solve(inner_env, starts) -> oracle rows`` (default: the exact oracle,
            in-process or on ``cfg.jobs`` workers, uncached).

    Returns:
        The :class:`Certificate`.

    Raises:
        ConfigError: Not a reach-avoid env, or bad settings.
    """
    cfg = cfg or CertifyConfig()
    inner = env.unwrapped if hasattr(env, "unwrapped") else env
    if not isinstance(inner, ReachAvoidEnv):
        raise ConfigError("env: certify needs a ReachAvoidEnv (possibly wrapped)")
    check_start_count(cfg.n, inner.task.dim, "n")  # before any start is drawn
    check_episode_memory(cfg.n, inner.task.dim, "n")
    starts = certificate_starts(inner.task, cfg.seed, cfg.n)
    if solve is None:
        solve = _exact_solver(cfg)
    oracle = solve(inner, starts)
    res = evaluate(policy, env, starts=starts, stability=False)
    return compute_certificate(oracle, res.records, cfg)


def _exact_solver(cfg: CertifyConfig) -> OracleSolver:
    from spt_dgpq.oracle import min_reach_times
    from spt_dgpq.studies.oracle_run import oracle_rows

    def solve(inner: ReachAvoidEnv, starts: FloatArray) -> list[dict[str, Any]]:
        res = min_reach_times(inner, starts, jobs=cfg.jobs, max_nodes=cfg.max_nodes)
        return oracle_rows(starts, res)

    return solve
