"""Every code block of README.md and docs/ works as written.

* ```` ```python ```` blocks run, each on its own (a fresh namespace with ``__name__`` set to
  ``"__main__"``, a new temporary working directory holding copies of ``examples/`` and
  ``benchmarks/tasks/`` and the files of the page's titled blocks), inside this process; a
  failure names the page and the line (a block that needs a missing optional extra is
  skipped).
* ```` ```bash ````, ```` ```sh ````, ```` ```shell ```` and ```` ```console ```` blocks (in a
  console block only the ``$ `` lines) are split into commands (``\\`` continuations joined,
  ``#`` comments dropped, ``&&``, ``||``, ``;`` and ``|`` separate commands) and each is
  checked without running anything:

  - ``spt-dgpq ...``: parsed by the click CLI (``make_context`` on the subcommand): the
    subcommand and every option exist and every value converts (the cheap ones, ``envs``,
    ``bound`` and ``certify --plan``, are also run and must exit 0); a ``--env`` is a registered
    id; a file argument (``--task``, a sweep spec) exists in the repository or is a titled
    block of the same page (```` ```toml title="my_cart.toml" ````); a run directory that is
    read (``evaluate``, ``certify``, ``train --resume``) is the ``--out`` of an earlier command
    on the same page;
  - ``python SCRIPT.py ...`` (``benchmarks/``, ``tools/``): the script exists and its
    ``argparse`` parser accepts the arguments (the script runs up to ``parse_args`` only);
  - ``make TARGET``: the Makefile has the target; ``pip install`` extras exist in
    ``pyproject.toml``; ``pytest`` paths exist; ``mkdocs``, ``cd``, ``ls``, ``cat`` are
    recognised and skipped;
  - anything else is an error: extend :data:`SKIPPED` or the checks here on purpose.

* A block without a language (or ``text``) that holds a ``spt-dgpq`` command line is an
  error too: tag it ``bash`` so that it is checked.

Blocks in README.md and the pages are small on purpose (tiny training budgets); the whole
module runs in well under a minute.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import runpy
import shlex
import shutil
import sys
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import click
import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
SHELL = {"bash", "sh", "shell", "console"}
#: Subcommands that are cheap enough to be run, not only parsed (and ``certify --plan``).
CHEAP = {"envs", "bound"}
#: Commands that are recognised and not checked further.
SKIPPED = {"cd", "ls", "cat", "mkdocs", ".venv/bin/mkdocs"}
#: Modules of the optional extras: a block that needs a missing one is skipped, not failed.
EXTRAS_MODULES = {"stable_baselines3", "torch", "moviepy", "ray", "tensorboardX", "rtamt"}
#: Folders copied into the working directory of every python block.
COPIED = ("examples", "benchmarks/tasks")
_FENCE = re.compile(r"^(?P<indent>\s*)(?P<fence>`{3,}|~{3,})\s*(?P<info>.*)$")
_TITLE = re.compile(r"""title=["']([^"']+)["']""")
_ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
_OPERATORS = {"&&", "||", ";", "|", "&"}


@dataclass(frozen=True)
class Block:
    """One fenced code block of a page."""

    page: Path
    line: int  # 1-based line of the opening fence
    lang: str
    title: str | None
    text: str

    @property
    def where(self) -> str:
        return f"{_rel(self.page)}:{self.line}"


@dataclass(frozen=True)
class Command:
    """One simple shell command of a block, with the page line it starts on."""

    page: Path
    line: int
    words: tuple[str, ...]

    @property
    def where(self) -> str:
        return f"{_rel(self.page)}:{self.line}"


def _rel(path: Path) -> str:
    try:
        return path.relative_to(ROOT).as_posix()
    except ValueError:
        return str(path)


def code_blocks(page: Path, text: str | None = None) -> list[Block]:
    """The fenced blocks of ``page`` (``text`` instead of its content, for the self-tests)."""
    lines = (page.read_text() if text is None else text).splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if m is None:
            i += 1
            continue
        fence, indent, info = m["fence"], len(m["indent"]), m["info"].strip()
        lang = info.split()[0].lstrip(".{").rstrip("}").lower() if info else ""
        title = _TITLE.search(info)
        body: list[str] = []
        j = i + 1
        while j < len(lines):
            close = lines[j].strip()
            if close.startswith(fence[0] * len(fence)) and not close.strip(fence[0]):
                break
            line = lines[j]
            body.append(line[min(indent, len(line) - len(line.lstrip())) :])
            j += 1
        blocks.append(Block(page, i + 1, lang, title[1] if title else None, "\n".join(body)))
        i = j + 1
    return blocks


def commands(block: Block) -> Iterator[Command]:
    """The simple commands of a shell block."""
    lines = block.text.splitlines()
    n = 0
    while n < len(lines):
        start = n
        line = lines[n]
        if block.lang == "console":
            if not line.startswith("$ "):
                n += 1
                continue
            line = line[2:]
        while line.rstrip().endswith("\\") and n + 1 < len(lines):
            n += 1
            line = line.rstrip()[:-1] + " " + lines[n]
        n += 1
        lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
        lexer.whitespace_split = True
        lexer.commenters = "#"
        words: list[str] = []
        for word in [*lexer, ";"]:
            if word in _OPERATORS:
                while words and _ASSIGNMENT.match(words[0]):
                    words.pop(0)  # VAR=value before the command
                if words:
                    yield Command(block.page, block.line + 1 + start, tuple(words))
                words = []
            else:
                words.append(word)


# --- the spt-dgpq command line --------------------------------------------------------------


@dataclass
class Session:
    """What earlier commands and blocks of one page made: run directories and files."""

    outs: set[str] = field(default_factory=set)
    files: set[str] = field(default_factory=set)


def _norm(path: str) -> str:
    return os.path.normpath(path)


def check_cli(args: Sequence[str], session: Session) -> str | None:
    """Parse ``spt-dgpq ARGS`` like the CLI would; the problem, or ``None``."""
    from spt_dgpq.cli import main

    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            ctx = _parse(main, "spt-dgpq", list(args), None)
    except click.exceptions.Exit:
        return None  # --help, --version
    except click.ClickException as exc:
        return exc.format_message()
    except Exception as exc:  # a parameter callback, e.g. --out ""
        return f"{type(exc).__name__}: {exc}"
    if ctx is None:
        return None
    return _check_values(ctx, session) or _run_if_cheap(list(args))


def _run_if_cheap(args: list[str]) -> str | None:
    """Run the commands that take well under a second (``envs``, ``bound``, ``certify --plan``)."""
    if not (args[0] in CHEAP or (args[0] == "certify" and "--plan" in args)):
        return None
    from click.testing import CliRunner

    from spt_dgpq.cli import main

    result = CliRunner().invoke(main, args)
    if result.exit_code != 0:
        return f"exit code {result.exit_code}: {result.output.strip()[-300:]}"
    return None


def _parse(
    cmd: click.Command, name: str, args: list[str], parent: click.Context | None
) -> click.Context | None:
    if not isinstance(cmd, click.Group):
        return cmd.make_context(name, args, parent=parent)
    ctx = click.Context(cmd, info_name=name, parent=parent, **cmd.context_settings)
    if not args or args[0].startswith("-"):
        cmd.make_context(name, args, parent=parent)  # group options (--version, --help)
        return None
    sub = cmd.get_command(ctx, args[0])
    if sub is None:
        raise click.UsageError(f"no such command {args[0]!r} of {ctx.command_path}")
    return _parse(sub, args[0], args[1:], ctx)


def _check_values(ctx: click.Context, session: Session) -> str | None:
    import gymnasium as gym

    import spt_dgpq  # noqa: F401  (registers the ids)

    for param in ctx.command.params:
        value = ctx.params.get(param.name or "")
        source = ctx.get_parameter_source(param.name or "")
        if value is None or source is not click.core.ParameterSource.COMMANDLINE:
            continue
        values = list(value) if isinstance(value, tuple | list) else [value]
        opts = getattr(param, "opts", [])
        if "--env" in opts:
            if value not in gym.registry:
                return f"--env {value}: not a registered env id"
        elif "--out" in opts:
            session.outs.add(_norm(str(value)))
        elif param.name in ("run_dir", "run_dirs", "resume_dir"):
            for v in values:
                if _norm(str(v)) not in session.outs:
                    return f"{v}: no earlier command on this page writes it (--out {v})"
        elif isinstance(param.type, click.Path) and not param.type.dir_okay:
            for v in values:
                if not (ROOT / v).is_file() and _norm(str(v)) not in session.files:
                    return f"{v}: no such file in the repository, nor a titled block here"
    given = {k for k, v in ctx.params.items() if v is not None}
    if ctx.command.name == "train" and not given & {"env_id", "task_file", "resume_dir"}:
        return "train needs --env ID or --task FILE (or --resume RUN_DIR)"
    return None


# --- python scripts, make, pip, pytest ------------------------------------------------------


class _Parsed(BaseException):
    """Raised by the patched ``parse_args`` once a script's arguments parsed."""


def check_script(script: str, args: Sequence[str]) -> str | None:
    """Run ``script`` up to its ``parse_args`` with ``args``; the problem, or ``None``."""
    path = ROOT / script
    if not path.is_file():
        return f"{script}: no such script"
    original = argparse.ArgumentParser.parse_args

    def parse_args(self: argparse.ArgumentParser, *a: object, **k: object) -> object:
        original(self, *a, **k)  # type: ignore[call-overload]
        raise _Parsed

    err = io.StringIO()
    argv = sys.argv
    sys.argv = [str(path), *args]
    argparse.ArgumentParser.parse_args = parse_args  # type: ignore[assignment,method-assign]
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            runpy.run_path(str(path), run_name="__main__")
    except _Parsed:
        return None
    except SystemExit as exc:
        if exc.code in (0, None):
            return None  # --help
        return err.getvalue().strip().splitlines()[-1] if err.getvalue() else str(exc)
    finally:
        argparse.ArgumentParser.parse_args = original  # type: ignore[method-assign]
        sys.argv = argv
    return f"{script}: ran to the end without parsing its arguments"


def _make_targets() -> set[str]:
    text = (ROOT / "Makefile").read_text()
    return set(re.findall(r"^([A-Za-z][\w.-]*):", text, re.MULTILINE))


def _extras() -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return set(project.get("optional-dependencies", {}))


def check_command(cmd: Command, session: Session) -> str | None:
    """The problem with one shell command, or ``None``."""
    words = list(cmd.words)
    head = words[0]
    if head in ("spt-dgpq", ".venv/bin/spt-dgpq", "$(BIN)/spt-dgpq"):
        return check_cli(words[1:], session)
    if Path(head).name in ("python", "python3") and len(words) > 1:
        if words[1] == "-m":
            module = words[2] if len(words) > 2 else ""
            if module == "spt_dgpq.cli":
                return check_cli(words[3:], session)
            if module == "pip":
                return _check_pip(words[3:])
            if module == "pytest":
                return _check_pytest(words[3:])
            return f"python -m {module}: not a command these docs may use"
        return check_script(words[1], words[2:])
    if head == "make":
        missing = [t for t in words[1:] if not t.startswith("-") and t not in _make_targets()]
        return f"make {' '.join(missing)}: no such target in the Makefile" if missing else None
    if Path(head).name in ("pip", "pip3"):
        return _check_pip(words[1:])
    if Path(head).name == "pytest":
        return _check_pytest(words[1:])
    if head in SKIPPED:
        return None
    return f"{head}: not a command the docs test knows (tests/docs/test_code_blocks.py)"


def _check_pip(args: Sequence[str]) -> str | None:
    if not args or args[0] != "install":
        return f"pip {' '.join(args)}: only 'pip install' is expected"
    for arg in args[1:]:
        m = re.search(r"\[([\w,-]+)\]", arg)
        if m:
            unknown = set(m[1].split(",")) - _extras()
            if unknown:
                return f"{arg}: no such extra {sorted(unknown)} in pyproject.toml"
    return None


def _check_pytest(args: Sequence[str]) -> str | None:
    for arg in args:
        if not arg.startswith("-") and not (ROOT / arg.split("::")[0]).exists():
            return f"pytest {arg}: no such test path"
    return None


# --- the tests ------------------------------------------------------------------------------


def _python_blocks() -> list[Block]:
    return [b for page in PAGES for b in code_blocks(page) if b.lang in ("python", "py")]


def _titled(page: Path) -> list[Block]:
    return [b for b in code_blocks(page) if b.title and b.lang not in SHELL | {"python"}]


def page_problems(page: Path, text: str | None = None) -> list[str]:
    """Every problem of the shell lines of one page, as ``file:line: command: problem``."""
    session = Session(files={_norm(b.title) for b in code_blocks(page, text) if b.title})
    problems = []
    for block in code_blocks(page, text):
        if block.lang in SHELL:
            for cmd in commands(block):
                problem = check_command(cmd, session)
                if problem:
                    problems.append(f"{cmd.where}: {shlex.join(cmd.words)}: {problem}")
        elif block.lang in ("", "text"):
            for k, line in enumerate(block.text.splitlines()):
                if re.match(r"^(\$ )?spt-dgpq\s", line):
                    problems.append(
                        f"{_rel(page)}:{block.line + 1 + k}: a command line in an untagged "
                        "block; tag the block ```bash so that it is checked"
                    )
    return problems


@pytest.mark.parametrize("page", PAGES, ids=[_rel(p) for p in PAGES])
def test_shell_commands_parse(page: Path) -> None:
    problems = page_problems(page)
    assert not problems, "\n".join(problems)


def run_block(block: Block, workdir: Path) -> None:
    """Run a python block in ``workdir`` (its tracebacks name the page's own lines)."""
    workdir.mkdir(parents=True, exist_ok=True)
    for folder in COPIED:
        shutil.copytree(ROOT / folder, workdir / folder, dirs_exist_ok=True)
    for titled in _titled(block.page):
        target = workdir / titled.title  # type: ignore[operator]
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(titled.text + "\n")
    code = compile("\n" * block.line + block.text, str(block.page), "exec")
    environ = dict(os.environ)
    cwd = Path.cwd()
    os.chdir(workdir)
    try:
        exec(code, {"__name__": "__main__"})
    finally:
        os.chdir(cwd)
        os.environ.clear()
        os.environ.update(environ)


@pytest.mark.parametrize("block", _python_blocks(), ids=lambda b: b.where)
def test_python_block_runs(block: Block, tmp_path: Path) -> None:
    try:
        run_block(block, tmp_path)
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.split(".")[0] in EXTRAS_MODULES:
            pytest.skip(f"{block.where}: needs an optional extra ({exc.name})")
        pytest.fail(f"{block.where}: the python block fails: {type(exc).__name__}: {exc}")
    except Exception as exc:
        pytest.fail(f"{block.where}: the python block fails: {type(exc).__name__}: {exc}")


# --- the checker itself can fail ------------------------------------------------------------

_BAD = """\
# A page

```bash
spt-dgpq train --env spt_dgpq/DCMotor-v0 --steps 10 --out runs/x
spt-dgpq evaluate runs/x --episodes 5
spt-dgpq train --stpes 10
spt-dgpq trian --steps 10
spt-dgpq train --steps ten \\
    --seed 0
spt-dgpq evaluate runs/never-written
spt-dgpq train --env spt_dgpq/NoSuchEnv-v0
spt-dgpq compare --task no/such/file.toml
spt-dgpq compare --task mine.toml && spt-dgpq oracle --task examples/tasks/dc_motor.toml
python benchmarks/oracle_speed.py --starts 10 --no-such-option
python benchmarks/no_such_script.py
make demo && make tset
pip install -e ".[peers,nosuchextra]"
rm -rf runs
spt-dgpq bound --gamma 1.5
```

```toml title="mine.toml"
name = "mine"
```

```
spt-dgpq envs
```
"""


def test_the_shell_check_names_each_bad_line() -> None:
    problems = page_problems(ROOT / "docs" / "bad.md", _BAD)
    lines = [p.split(": ", 1)[0] for p in problems]
    expected = (6, 7, 8, 10, 11, 12, 14, 15, 16, 17, 18, 19, 27)
    assert lines == [f"docs/bad.md:{n}" for n in expected]
    assert "--stpes" in problems[0] and "trian" in problems[1] and "ten" in problems[2]
    assert "must lie in (0, 1)" in problems[11]  # bound is cheap: it was run


def test_train_without_a_plant_is_a_problem() -> None:
    page = "# A page\n\n```bash\nspt-dgpq train --steps 10 --out runs/x\n```\n"
    (problem,) = page_problems(ROOT / "docs" / "bad.md", page)
    assert problem.startswith("docs/bad.md:4: ") and "--env ID or --task FILE" in problem


def test_a_failing_python_block_names_its_line(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text("# A page\n\n```python\nx = 1\nraise ValueError(x)\n```\n")
    (block,) = code_blocks(page)
    with pytest.raises(ValueError) as info:
        run_block(block, tmp_path / "work")
    assert info.traceback[-1].lineno + 1 == 5  # 0-based in pytest's traceback
    assert str(info.traceback[-1].path) == str(page)
