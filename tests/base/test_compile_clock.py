"""Compilation is measured apart from training (``compile_s``, ``time/compile_s``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from spt_dgpq import _numba

pytestmark = pytest.mark.skipif(not _numba.NUMBA_ENABLED, reason="needs numba")


def test_compile_seconds_grow_by_a_compilation_and_count_nested_ones_once() -> None:
    import numba

    @numba.njit(cache=False)
    def inner(x: float) -> float:
        return x * 2.0 + 1.0

    @numba.njit(cache=False)
    def outer(x: float) -> float:
        return inner(x) - 3.0

    before, cpu_before = _numba.compile_seconds(), _numba.compile_cpu_seconds()
    t0 = time.perf_counter()
    assert outer(2.0) == 2.0
    elapsed = time.perf_counter() - t0
    grew = _numba.compile_seconds() - before
    assert 0.0 < grew <= elapsed + 1e-6  # nested: counted once, never more than the wall
    assert _numba.compile_cpu_seconds() >= cpu_before
    again = _numba.compile_seconds()
    assert outer(3.0) == 4.0  # compiled: no more compile time
    assert _numba.compile_seconds() == again


def test_a_cold_run_reports_compilation_apart_from_training(tmp_path: Path) -> None:
    """A run with an empty numba cache: ``compile_s`` holds the compile, ``train_s`` not."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "spt_dgpq.cli", "train", "--env", "spt_dgpq/AircraftPitch-v0"]
    cmd += ["--algo", "spt-dgpq", "--steps", "300", "--out", str(out)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    info = json.loads((out / "metrics.json").read_text())["run_info"]
    assert info["compile_s"] > 0.2  # SPT-DGPQ's kernels compile in about 2 s
    assert info["train_s"] < info["compile_s"]  # 300 steps take milliseconds once compiled
    header, *rows = (out / "progress.csv").read_text().splitlines()
    cols = header.split(",")
    last = dict(zip(cols, rows[-1].split(","), strict=True))
    assert float(last["time/compile_s"]) > 0.2
    assert float(last["time/wall_s"]) < float(last["time/compile_s"])
