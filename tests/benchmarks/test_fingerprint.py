"""``benchmarks/fingerprint.py``: the behaviour record a refactor must leave unchanged."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import pytest

from spt_dgpq import SPTDGPQ, SPTCPace

ROOT = Path(__file__).resolve().parents[2]


def _load(monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    spec = importlib.util.spec_from_file_location("fingerprint", ROOT / "benchmarks/fingerprint.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "TASKS", (("dc_motor", "spt_dgpq/DCMotor-v0", 2000),))
    monkeypatch.setattr(
        module,
        "LEARNERS",
        (("spt-cpace", SPTCPace, {}, 300), ("spt-dgpq", SPTDGPQ, {}, 200)),
    )
    return module


def test_two_records_agree_and_a_change_is_reported(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fp = _load(monkeypatch)
    a, b, old = tmp_path / "a", tmp_path / "b", tmp_path / "old"
    assert fp.main(["--out", str(a)]) == 0
    assert fp.main(["--out", str(b)]) == 0
    assert fp.main(["--models", str(a), "--out", str(old)]) == 0  # the saved files, reloaded
    assert fp.main(["--compare", str(a), str(b)]) == 0
    record = json.loads((a / "fingerprint.json").read_text())
    assert set(record["learners"]) == {"dc_motor/spt-cpace", "dc_motor/spt-dgpq"}
    assert len(record["learners"]["dc_motor/spt-cpace"]["actions"]) == 300
    reloaded = json.loads((old / "fingerprint.json").read_text())
    assert reloaded["learners"] == record["learners"]
    record["learners"]["dc_motor/spt-dgpq"]["actions"][0] += 1
    (b / "fingerprint.json").write_text(json.dumps(record))
    capsys.readouterr()
    assert fp.main(["--compare", str(a), str(b)]) == 1
    assert "DIFFERS learners/dc_motor/spt-dgpq" in capsys.readouterr().out
