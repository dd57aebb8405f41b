"""The learner's update-rule variants (``DGPQConfig.algorithm``) on hand-checkable counts."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import pytest

import spt_dgpq  # noqa: F401  (registers the benchmark ids)
from spt_dgpq import ConfigError
from spt_dgpq.learner import SPTDGPQ, DGPQConfig

MOTOR = "spt_dgpq/DCMotor-v0"


def _count_resets(agent: SPTDGPQ) -> list[int]:
    """Wrap every GP's reset so that calls are counted per action."""
    counts = [0] * len(agent.gps)
    for i, gp in enumerate(agent.gps):
        original = gp.reset

        def counted(*args: Any, _i: int = i, _orig: Any = original, **kw: Any) -> Any:
            counts[_i] += 1
            return _orig(*args, **kw)

        gp.reset = counted  # type: ignore[method-assign]
    return counts


@pytest.mark.parametrize(("algorithm", "per_update"), [("dgpq", "all"), ("printed", "one")])
def test_reset_rule(algorithm: str, per_update: str) -> None:
    agent = SPTDGPQ(gym.make(MOTOR), seed=0, algorithm=algorithm)
    counts = _count_resets(agent)
    agent.learn(3000)
    updates = agent.stats.successful_updates
    assert updates > 0
    expected = updates * (len(agent.gps) if per_update == "all" else 1)
    assert sum(counts) == expected


def test_printed_uses_the_paper_margin_and_bonus(monkeypatch: pytest.MonkeyPatch) -> None:
    """Written values are ``mean + eps/2`` and need a gap above ``eps`` (lines 17-18)."""
    agent = SPTDGPQ(gym.make(MOTOR), seed=1, algorithm="printed", epsilon=0.01)
    written: list[tuple[float, float]] = []
    insert = agent.table.update_unchecked

    def spy(f: Any, g: Any, a: int, mu: float) -> bool:
        written.append((float(agent.table.values_unchecked(f)[a]), mu))
        return bool(insert(f, g, a, mu))

    monkeypatch.setattr(agent.table, "update_unchecked", spy)
    agent.learn(3000)
    assert written
    for before, mu in written:
        # mu = mean + eps/2 with before - mean > eps, so mu < before - eps/2
        assert mu < before - 0.5 * 0.01 + 1e-12


def test_algorithm_is_validated() -> None:
    with pytest.raises(ConfigError, match=r"^algorithm: must be"):
        DGPQConfig(algorithm="nope")  # type: ignore[arg-type]


def test_printed_is_deterministic() -> None:
    a = SPTDGPQ(gym.make(MOTOR), seed=3, algorithm="printed").learn(2000)
    b = SPTDGPQ(gym.make(MOTOR), seed=3, algorithm="printed").learn(2000)
    assert a.get_stats()["train/table_size"] == b.get_stats()["train/table_size"]
    assert a.stats.successful_updates == b.stats.successful_updates
