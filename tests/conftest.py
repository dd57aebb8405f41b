"""Shared test helpers, as fixtures.

* ``config_error(field)``: ``pytest.raises(ConfigError)`` whose message starts with ``field``
  (the project's one-line errors always name the offending field first).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from spt_dgpq import ConfigError


def _config_error(field: str) -> Any:
    return pytest.raises(ConfigError, match=rf"^{field}")


@pytest.fixture
def config_error() -> Callable[[str], Any]:
    """``config_error(field)``: expect a ConfigError naming ``field`` first."""
    return _config_error
