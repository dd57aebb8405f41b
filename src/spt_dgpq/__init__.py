"""spt-dgpq: safe and PAC time-optimal reach-avoid control with Delayed GP Q-learning."""

from __future__ import annotations

from spt_dgpq._version import __version__

__all__ = ["__version__"]
