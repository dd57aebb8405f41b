"""The single documented error type raised on bad user input."""

from __future__ import annotations

__all__ = ["ConfigError", "SaveFileError"]


class ConfigError(ValueError):
    """Invalid user input (configuration, dimensions, values).

    The message is one line that names the offending field and says how to fix it.
    It subclasses :class:`ValueError` so generic handlers keep working.
    """


class SaveFileError(ConfigError):
    """A saved file is missing, truncated, corrupt, foreign or from a newer format version."""
