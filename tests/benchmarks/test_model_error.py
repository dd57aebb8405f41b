"""``benchmarks/model_error.py``: the one-step predictors on a linear and a nonlinear plant."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("model_error", ROOT / "benchmarks/model_error.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_linear_fit_is_exact_on_a_linear_plant_and_not_on_the_pendulum() -> None:
    me = _load()
    dc = me.measure("spt_dgpq/DCMotor-v0", 3000, 100, 0.1, 50)
    assert dc["n"] > 50
    assert 0 <= dc["lin_p90"] < 1e-3 * dc["near_med"]  # the DC motor is linear: the fit is exact
    assert 0 <= dc["slope_p90"] < 1e-3 * dc["near_med"]  # and so is the nearest plus its slope
    pend = me.measure("spt_dgpq/InvertedPendulum-v0", 3000, 100, 0.1, 50)
    assert pend["lin_med"] > 10 * pend["near_med"] > 0  # a global fit misses the nonlinearity
    assert pend["slope_med"] < pend["lin_med"]  # a local correction of the nearest is far better
