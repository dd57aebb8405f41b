"""Package version (single source of truth)."""

from __future__ import annotations

__all__ = ["__version__"]

__version__ = "0.2.0"
