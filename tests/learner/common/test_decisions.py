"""``held_actions``: SB3's recurrent ``state`` carrying decisions held for ``k`` steps."""

from __future__ import annotations

import numpy as np
import pytest

from spt_dgpq._errors import ConfigError
from spt_dgpq.learner.common.decisions import held_actions


def _decide(rows: np.ndarray) -> np.ndarray:
    return rows[:, 0].astype(np.int64)  # the "policy" reads the action off the observation


def test_rows_hold_independently_and_restart_at_their_episode_start() -> None:
    obs = np.array([[1.0], [2.0], [0.0]])
    acts, state = held_actions(_decide, obs, None, None, 3, 4)
    assert acts.tolist() == [1, 2, 0] and state.tolist() == [[1, 2], [2, 2], [0, 2]]
    new = np.array([[3.0], [3.0], [3.0]])
    acts, state = held_actions(_decide, new, state, np.array([False, True, False]), 3, 4)
    assert acts.tolist() == [1, 3, 0] and state[:, 1].tolist() == [1, 2, 1]
    acts, state = held_actions(_decide, new, state, None, 3, 4)
    acts, state = held_actions(_decide, new, state, None, 3, 4)
    assert acts.tolist() == [3, 3, 3]  # rows 0 and 2 decided afresh, row 1 still holds its 3


def test_a_single_observation_gives_a_0d_action_and_a_2_vector() -> None:
    act, state = held_actions(_decide, np.array([2.0]), None, True, 2, 3)
    assert act.shape == () and int(act) == 2 and state.tolist() == [2, 1]


def test_episode_start_of_the_wrong_length_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"^episode_start: "):
        held_actions(_decide, np.zeros((2, 1)), None, np.array([True, False, True]), 2, 3)
