"""``benchmarks/train_growth.py``: the growth rows are measured where they say (tiny marks)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "train_growth", ROOT / "benchmarks/train_growth.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_rows_at_every_mark_with_the_stored_samples(monkeypatch: pytest.MonkeyPatch) -> None:
    growth = _load()
    monkeypatch.setattr(growth, "MARKS", (600, 900, 5_000))
    monkeypatch.setattr(growth, "WINDOW", 100)
    rows = growth.run("spt_dgpq/AircraftPitch-v0", 1000, 0, {"shield_depth": 0})
    assert [r["steps"] for r in rows] == [600, 900]  # marks beyond the run are not reached
    for r in rows:
        assert r["samples"] <= r["steps"] and r["samples"] > 0
        assert r["cpu_us_per_step"] > 0 and r["wall_us_per_step"] > 0
        assert r["buffer_mib"] > 0 and r["peak_rss_mib"] > 0
    assert rows[0]["cpu_ratio"] == 1.0
    assert rows[1]["cpu_ratio"] == round(rows[1]["cpu_us_per_step"] / rows[0]["cpu_us_per_step"], 2)
    merged = growth.run("spt_dgpq/AircraftPitch-v0", 1000, 0, {"merge_radius": 0.5})
    assert merged[-1]["samples"] < rows[-1]["samples"]  # the setting reaches the learner


def test_the_targets_are_checked_at_the_last_mark() -> None:
    growth = _load()
    row = {"steps": 40_000, "cpu_us_per_step": 40.0, "peak_rss_mib": 200.0, "samples": 40_000}
    ok = {**row, "steps": 10**6, "cpu_us_per_step": 80.0, "peak_rss_mib": 512.0}
    got = growth.targets([row, ok])
    assert got == {
        "steps": 10**6,
        "cpu_ratio": 2.0,
        "cpu_ratio_ok": True,
        "peak_rss_mib": 512.0,
        "peak_rss_ok": True,
        "samples": 40_000,
    }
    slow = growth.targets([row, {**ok, "cpu_us_per_step": 81.0, "peak_rss_mib": 513.0}])
    assert not slow["cpu_ratio_ok"] and not slow["peak_rss_ok"]
