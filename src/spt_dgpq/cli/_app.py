"""The click group ``spt-dgpq``, its error handling and the shared option parsers."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

import click

from spt_dgpq._errors import ConfigError
from spt_dgpq._pool import one_line
from spt_dgpq._version import __version__
from spt_dgpq.learner.registry import learners

__all__ = ["fail", "main", "parse_env_kwargs", "parse_overrides", "split_list"]


def fail(message: object, code: int = 2) -> NoReturn:
    """Print ``error: <message>`` (one line) to stderr and exit with ``code``."""
    click.echo(f"error: {one_line(message)}", err=True)
    sys.exit(code)


class _Main(click.Group):
    """A group whose :meth:`main` turns every user error into ``error: <message>`` + exit 2."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        """Run the CLI; with ``standalone_mode=False`` exceptions propagate as in click."""
        call = dict(args=args, prog_name=prog_name, complete_var=complete_var, **extra)
        if not standalone_mode:
            return super().main(standalone_mode=False, **call)
        try:
            rv = super().main(standalone_mode=False, **call)
        except click.exceptions.Abort as exc:
            if isinstance(exc.__cause__, KeyboardInterrupt):
                fail("interrupted", 130)
            fail("aborted", 1)
        except click.UsageError as exc:
            hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
            fail(f"{exc.format_message()}{hint}", 2)
        except click.ClickException as exc:
            fail(exc.format_message(), 2)
        except ConfigError as exc:  # includes SaveFileError
            fail(exc, 2)
        except OSError as exc:
            where = f": {exc.filename}" if getattr(exc, "filename", None) else ""
            fail(f"{exc.strerror or exc}{where}", 2)
        sys.exit(rv if isinstance(rv, int) and not isinstance(rv, bool) else 0)


@click.group(
    cls=_Main,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.version_option(
    __version__, "--version", prog_name="spt-dgpq", message="%(prog)s %(version)s"
)
def main() -> None:
    """SPT-DGPQ: safe and PAC time-optimal reach-avoid control with Delayed GP Q-learning.

    Typical use: `spt-dgpq train --out runs/motor`, then `spt-dgpq evaluate runs/motor`.
    The default learner is SPT-CPACE; `--algo spt-dgpq` trains the paper's SPT-DGPQ.
    `spt-dgpq demo` runs everything on a small default.
    """


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """Parse ``--set KEY=VALUE`` items into learner-config overrides.

    Keys are field names of a learner's config class
    (of any registered learner: :class:`~spt_dgpq.learner.cpace.config.CPaceConfig` of the
    default SPT-CPACE, :class:`~spt_dgpq.learner.dgpq.config.DGPQConfig` of SPT-DGPQ, ...;
    ``-`` may stand for ``_``);
    which learner takes them is checked by :class:`~spt_dgpq.pipeline.config.ExperimentConfig`
    (a key of the other learner is named with the ``--algo`` that takes it). Values are parsed
    as JSON (``0.9``, ``[0.1, 0.2]``, ``null``), falling back to the raw string
    (``metric=l2``). A repeated key keeps the last value.

    Args:
        items: The ``KEY=VALUE`` strings.

    Returns:
        ``{field: value}``.

    Raises:
        ConfigError: On a malformed item or an unknown key (the key is named).
    """
    allowed = sorted({key for spec in learners() for key in spec.settings_keys})
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key:
            raise ConfigError(f"--set: expected KEY=VALUE (got {item!r}); e.g. --set gamma=0.9")
        if key not in allowed:
            raise ConfigError(
                f"--set: unknown learner setting {key!r}; allowed: {', '.join(allowed)}"
            )
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw.strip()
    return out


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """Parse ``--env-kwargs`` (a JSON object of ``gymnasium.make`` keyword arguments).

    Args:
        text: The JSON text, or ``None`` for no kwargs.

    Returns:
        The kwargs dict.

    Raises:
        ConfigError: On invalid JSON, a non-object, or a ``reward`` key (use ``--reward``).
    """
    if text is None:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"--env-kwargs: not valid JSON ({exc.msg} at character {exc.pos}); "
            "pass an object such as '{\"horizon\": 50}'"
        ) from None
    if not isinstance(value, dict):
        raise ConfigError(
            f"--env-kwargs: must be a JSON object (got {type(value).__name__}); "
            "pass e.g. '{\"horizon\": 50}'"
        )
    if "reward" in value:
        raise ConfigError(
            "--env-kwargs: 'reward' is chosen with --reward; pass reward arguments as "
            "'{\"reward_kwargs\": {...}}'"
        )
    return value


def split_list(text: str | None) -> tuple[str, ...] | None:
    """``"a, b"`` -> ``("a", "b")``; ``None`` stays ``None``."""
    if text is None:
        return None
    return tuple(x.strip() for x in text.split(",") if x.strip())
