"""Griffe extension of the docs site: the docstrings' reST markup, shown as Markdown.

The docstrings are Google style (the sections mkdocstrings parses) with a few reST
constructs inside: Sphinx roles (``:class:`~spt_dgpq.envs.ReachAvoidEnv```), literal blocks
after ``::`` and ``.. math::`` blocks. This extension rewrites them for the API reference
only (the source stays as it is): a role becomes inline code of its target (``~`` keeps the
last name, a leading ``.`` is dropped), ``::`` at the end of a line becomes ``:`` and a
``.. math::`` line is dropped, so that the indented block after each renders as code.
Loaded by ``mkdocs.yml`` (``plugins.mkdocstrings...extensions``); not a page of the site.
"""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj|const):`([^`]+)`")
_MATH = re.compile(r"^(\s*)\.\. math::\s*$", re.MULTILINE)
_LITERAL = re.compile(r"(\S)::$", re.MULTILINE)


def _target(match: re.Match[str]) -> str:
    text = match.group(1).strip()
    if "<" in text and text.endswith(">"):  # :class:`title <target>`
        text = text.split("<", 1)[0].strip()
    elif text.startswith("~"):
        text = text[1:].rsplit(".", 1)[-1]
    return f"`{text.lstrip('.')}`"


def markdown(text: str) -> str:
    """The docstring ``text`` with its reST markup rewritten as Markdown."""
    text = _ROLE.sub(_target, text)
    text = _MATH.sub(r"\1", text)
    return _LITERAL.sub(r"\1:", text)


class SphinxRoles(griffe.Extension):
    """Rewrite every docstring's reST markup once it is loaded."""

    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        """Rewrite the docstring of ``obj`` (modules, classes, functions, attributes)."""
        if obj.docstring is not None:
            obj.docstring.value = markdown(obj.docstring.value)
