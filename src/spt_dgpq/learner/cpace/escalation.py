"""When SPT-CPACE raises its decision interval (``CPaceConfig.escalate_after``), and to what.

Optimistic exploration one step at a time finds a target that lies "uphill" only if one
step's action changes the learned values by more than their resolution; on a plant sampled
finely for its dynamics (a car that must swing back and forth to climb a hill) it does not,
and no training episode ever reaches the target. Holding each action for several steps
(a decision interval ``k``, an action repeat) makes every decision move the state ``k``
times as far; the learner then starts afresh at ``4 k``. The rule looks only at the
training episodes' outcomes, so a task whose training reaches the target within
``escalate_after`` steps learns exactly as with ``escalate_after = 0``.
"""

from __future__ import annotations

from spt_dgpq.learner.common.stats import LearnerStats
from spt_dgpq.learner.cpace.config import CPaceConfig

__all__ = ["ESCALATION_FACTOR", "escalation_due", "next_interval"]

#: The decision interval is multiplied by this at each escalation.
ESCALATION_FACTOR = 4


def next_interval(config: CPaceConfig, k: int) -> int:
    """The interval after ``k`` (``ESCALATION_FACTOR k``, at most ``max_decision_interval``)."""
    return max(k, min(ESCALATION_FACTOR * k, config.max_decision_interval))


def escalation_due(config: CPaceConfig, k: int, mark: tuple[int, int], stats: LearnerStats) -> bool:
    """Whether the interval ``k`` is raised now (call after an episode has been recorded).

    Args:
        config: The learner's settings (``escalate_after``, ``max_decision_interval``).
        k: The current decision interval.
        mark: ``(steps, successes)``: the training steps and successes (``stats``'s
            cumulative counts) when this interval began.
        stats: The run's counters (``timesteps``, ``successes``).

    Returns:
        ``True`` when ``escalate_after > 0``, the interval can still grow, no episode since
        the interval began has reached the target and ``escalate_after`` environment steps
        have passed since it began (its warm-up included).
    """
    steps, successes = mark
    return (
        config.escalate_after > 0
        and next_interval(config, k) > k
        and stats.successes == successes
        and stats.timesteps - steps >= config.escalate_after
    )
