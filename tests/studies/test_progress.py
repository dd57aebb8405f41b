"""The shared progress of the studies (:mod:`spt_dgpq.studies.progress`)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from spt_dgpq.studies import compare, reproduce
from spt_dgpq.studies.progress import RunProgress


def _not_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False)


def test_log_lines_off_a_terminal_count_from_the_reused_runs(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _not_a_terminal(monkeypatch)
    lines: list[str] = []
    with RunProgress(5, 2, None, lines.append, "compare") as bar:
        assert bar.log_lines and bar.count == 2
        bar.done("spt-cpace/seed0", f" done ({1.26:.1f} s)")  # compare's detail
        bar.done("DCMotor-v0/spt-dgpq/seed0", ": success 50.0 %, trained in 3.0 s")
    assert lines == [
        "[3/5] spt-cpace/seed0 done (1.3 s)",
        "[4/5] DCMotor-v0/spt-dgpq/seed0: success 50.0 %, trained in 3.0 s",
    ]
    assert bar.count == 4 and bar.bar.disable  # log lines, no bar


@pytest.mark.parametrize("progress", [True, False])
def test_an_explicit_choice_sends_no_log_lines(
    progress: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    _not_a_terminal(monkeypatch)
    lines: list[str] = []
    with RunProgress(2, 0, progress, lines.append, "reproduce") as bar:
        assert not bar.log_lines
        assert bar.bar.disable is (not progress)
        bar.done("x", " done (0.0 s)")
    assert lines == [] and bar.count == 1


def test_both_runners_use_it() -> None:
    here = Path(compare.__file__).parent, Path(reproduce.__file__).parent
    for folder in here:
        text = (folder / "runner.py").read_text(encoding="utf-8")
        assert "from spt_dgpq.studies.progress import RunProgress" in text
        assert not re.search(r"^class _Progress\b", text, flags=re.MULTILINE)
