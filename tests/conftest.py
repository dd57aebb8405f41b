"""Shared test helpers, as fixtures.

* ``config_error(field)``: ``pytest.raises(ConfigError)`` whose message starts with ``field``
  (the project's one-line errors always name the offending field first).
* ``model_step(agent, s, p, j)``: SPT-CPACE's one-step model in plain Python, the step of
  features ``p`` by stored sample ``j`` of the compact state ``s`` (the deploy rules' rule).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from spt_dgpq import ConfigError
from spt_dgpq.learner.cpace.kernels.sweep import views_py


@pytest.fixture(scope="session", autouse=True)
def _kernels_compiled_in_halves(request: pytest.FixtureRequest) -> None:
    """Each xdist worker first compiles one half of SPT-CPACE's kernels (numba caches both).

    On a fresh clone every worker would otherwise compile all of them (about a minute each,
    at once); with two workers each compiles one half and loads the other from the cache.
    """
    worker = getattr(request.config, "workerinput", {}).get("workerid", "")
    if worker.startswith("gw"):
        from spt_dgpq.learner.cpace.kernels.precompile import GROUPS, precompile

        groups = sorted(GROUPS)
        precompile(groups[int(worker[2:]) % len(groups)])


def _config_error(field: str) -> Any:
    return pytest.raises(ConfigError, match=rf"^{field}")


@pytest.fixture
def config_error() -> Callable[[str], Any]:
    """``config_error(field)``: expect a ConfigError naming ``field`` first."""
    return _config_error


def _model_step(agent: Any, s: dict[str, np.ndarray], p: np.ndarray, j: int) -> np.ndarray:
    """``p + y_j - x_j``, plus ``J_b (p - x_j)`` (``b = a_j``) where the agent's slopes are on.

    Summed in the kernels' order, so the result is theirs bit for bit.
    """
    G, _ = views_py(*agent._fb)
    X, Y = s["X"][j], s["Y"][j]
    out = p + Y - X
    if G.slope_on[0] > 0.0:
        J = G.slope[int(s["act"][j])]
        for t in range(p.shape[0]):
            acc = 0.0
            for u in range(p.shape[0]):
                acc += float(J[t, u]) * (float(p[u]) - float(X[u]))
            out[t] += acc
    return out


@pytest.fixture
def model_step() -> Callable[..., np.ndarray]:
    """``model_step(agent, s, p, j)``: the deploy rules' one-step model in plain Python."""
    return _model_step
