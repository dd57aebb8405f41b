"""Progress over the runs of a study: a tqdm bar on a terminal, else one log line per run.

Shared by ``spt-dgpq compare`` (:mod:`spt_dgpq.studies.compare.runner`) and ``spt-dgpq
reproduce`` (:mod:`spt_dgpq.studies.reproduce.runner`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from types import TracebackType

from tqdm.auto import tqdm

__all__ = ["RunProgress"]


class RunProgress:
    """A tqdm bar over runs, or one log line per finished run when not on a terminal.

    With ``progress=None`` the bar is shown when stderr is a terminal; otherwise each
    :meth:`done` sends ``[<count>/<total>] <name><detail>`` through ``say``. With
    ``progress=True`` / ``False`` the bar is shown / hidden and no log lines are sent.

    Attributes:
        log_lines: Whether :meth:`done` sends log lines (no bar, not on a terminal).
        say: Receives the log lines.
        total: Runs in all (finished ones included).
        count: Runs finished so far.
        bar: The tqdm bar (disabled when not shown).
    """

    def __init__(
        self,
        total: int,
        done: int,
        progress: bool | None,
        say: Callable[[str], None],
        desc: str,
    ) -> None:
        """Start the bar.

        Args:
            total: Runs in all.
            done: Runs already finished (reused), counted from the start.
            progress: Show the bar; ``None``: when stderr is a terminal, else log lines.
            say: Receives the log lines.
            desc: The bar's label (the study's command, e.g. ``"compare"``).
        """
        tty = sys.stderr.isatty()
        self.log_lines: bool = progress is None and not tty
        self.say = say
        self.total = total
        self.count = done
        self.bar = tqdm(
            total=total,
            initial=done,
            desc=desc,
            unit="run",
            disable=not (tty if progress is None else progress),
            file=sys.stderr,
        )

    def done(self, name: str, detail: str) -> None:
        """Count one finished run: advance the bar, or log ``[i/n] <name><detail>``.

        Args:
            name: The run's name (shown after the bar and in the log line).
            detail: Appended to the name in the log line (e.g. ``" done (1.2 s)"``).
        """
        self.count += 1
        self.bar.set_postfix_str(name, refresh=False)
        self.bar.update(1)
        if self.log_lines:
            self.say(f"[{self.count}/{self.total}] {name}{detail}")

    def close(self) -> None:
        """Close the bar."""
        self.bar.close()

    def __enter__(self) -> RunProgress:
        """The progress itself; the bar is closed on leaving the ``with`` block."""
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close the bar."""
        self.close()
