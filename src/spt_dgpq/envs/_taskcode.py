"""User code named by task files: importing it, trusting it, and carrying it to workers.

The project's rule (``docs/tasks.md``): **user code is imported only from a task file the
user passes explicitly** (``--task FILE``, :func:`~spt_dgpq.envs.taskfile.load_task`,
``gymnasium.make("spt_dgpq/Task-v0", task=path)``), never from a save file, a run directory's
``config.json`` or a sweep spec's nested data.

Loading such a file *trusts* it: its content hash (SHA-256) is registered in this process,
and its path is added to the environment variable :data:`TRUST_ENV` (``os.pathsep``
separated) so that worker processes spawned later (the process pool, the oracle's workers)
trust the same files. A task *dict* whose dynamics is user code (as stored in
``config.json`` or a model's metadata) builds only when the task file it records (by hash)
is trusted; otherwise it is refused with a one-line error asking for the file.

Objects made by user factories pickle as "rebuild from the trusted task file with these
keyword arguments" (:mod:`copyreg`), so they reach spawn workers although their module was
loaded from a file path and is not importable by name.
"""

from __future__ import annotations

import copyreg
import hashlib
import importlib
import importlib.util
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from spt_dgpq._errors import ConfigError

__all__ = [
    "TRUST_ENV",
    "CodeRef",
    "file_sha256",
    "forget_trusted",
    "is_trusted",
    "load_factory",
    "make_user_object",
    "parse_code_ref",
    "trust",
    "trusted_path",
]

#: Environment variable listing the trusted task files (inherited by worker processes).
TRUST_ENV = "SPT_DGPQ_TASK_FILES"

# task-file sha256 -> absolute path of a trusted task file
_TRUSTED: dict[str, str] = {}
# (base dir, code ref, code sha256) -> loaded factory
_FACTORIES: dict[tuple[str, str], tuple[Callable[..., Any], str | None]] = {}


@dataclass(frozen=True)
class CodeRef:
    """A parsed ``code`` reference.

    ``"file.py:attr"`` (a file relative to the task file) or ``"package.module:attr"``.
    """

    text: str
    target: str
    attr: str

    @property
    def is_file(self) -> bool:
        """Whether the reference names a ``.py`` file (else an importable module)."""
        return self.target.endswith(".py")


def parse_code_ref(text: Any, field: str) -> CodeRef:
    """Parse ``"file.py:Name"`` or ``"module:Name"``.

    Raises:
        ConfigError: Not a string of that form.
    """
    hint = 'write e.g. "my_car.py:Car" (a file next to the task file) or "package.module:Car"'
    if not isinstance(text, str) or text.count(":") != 1:
        raise ConfigError(
            f"{field}: must be 'file.py:attr' or 'module:attr' (got {text!r}); {hint}"
        )
    target, attr = (s.strip() for s in text.split(":"))
    if not target or not attr.isidentifier():
        raise ConfigError(
            f"{field}: must be 'file.py:attr' or 'module:attr' (got {text!r}); {hint}"
        )
    if not target.endswith(".py") and not all(p.isidentifier() for p in target.split(".")):
        raise ConfigError(f"{field}: {target!r} is neither a .py file nor a module name; {hint}")
    return CodeRef(text, target, attr)


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def trust(path: str | os.PathLike[str], sha256: str) -> None:
    """Trust the task file ``path`` (content hash ``sha256``) here and in later workers."""
    absolute = str(Path(path).resolve())
    _TRUSTED[sha256] = absolute
    listed = [p for p in os.environ.get(TRUST_ENV, "").split(os.pathsep) if p]
    if absolute not in listed:
        os.environ[TRUST_ENV] = os.pathsep.join([*listed, absolute])


def trusted_path(sha256: str) -> str | None:
    """The trusted task file with this content hash (also from :data:`TRUST_ENV`), or ``None``."""
    hit = _TRUSTED.get(sha256)
    if hit is not None:
        return hit
    for p in os.environ.get(TRUST_ENV, "").split(os.pathsep):
        if not p:
            continue
        try:
            if file_sha256(p) == sha256:
                _TRUSTED[sha256] = p
                return p
        except OSError:
            continue
    return None


def is_trusted(sha256: str) -> bool:
    """Whether a task file with this content hash was passed explicitly (here or to a parent)."""
    return trusted_path(sha256) is not None


def forget_trusted() -> None:
    """Forget every trusted task file (this process and :data:`TRUST_ENV`); for tests."""
    _TRUSTED.clear()
    _FACTORIES.clear()
    os.environ.pop(TRUST_ENV, None)


def _module_from_file(path: Path, field: str) -> ModuleType:
    digest = file_sha256(path)[:12]
    name = f"_spt_dgpq_user_{path.stem}_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"{field}: cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and same-process pickling look it up here
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # not KeyboardInterrupt
        sys.modules.pop(name, None)
        raise ConfigError(
            f"{field}: importing {path} failed ({type(exc).__name__}: {exc})"
        ) from None
    return module


def _code_sha(ref: CodeRef, base: Path, module: ModuleType) -> str | None:
    if ref.is_file:
        return file_sha256(base / ref.target)
    src = getattr(module, "__file__", None)
    return file_sha256(src) if src and str(src).endswith(".py") else None


def load_factory(ref: CodeRef, base: Path, field: str) -> tuple[Callable[..., Any], str | None]:
    """Import the class or factory ``ref`` names (a file relative to ``base`` or a module).

    Only call this for a task file the user passed explicitly (see the module docstring).

    Returns:
        ``(factory, code_sha256)``: the callable and the hash of its source file (``None``
        when the module has no ``.py`` file).

    Raises:
        ConfigError: Missing file or module, an import error, a missing or non-callable
            attribute (naming ``field``).
    """
    key = (str(base), ref.text)
    hit = _FACTORIES.get(key)
    if hit is not None and (not ref.is_file or hit[1] == file_sha256(base / ref.target)):
        return hit
    if ref.is_file:
        path = base / ref.target
        if not path.is_file():
            raise ConfigError(f"{field}: no file {path} (paths are relative to the task file)")
        module = _module_from_file(path, field)
    else:
        try:
            module = importlib.import_module(ref.target)
        except (Exception, SystemExit) as exc:  # not KeyboardInterrupt
            raise ConfigError(
                f"{field}: cannot import module {ref.target!r} ({type(exc).__name__}: {exc})"
            ) from None
    factory = getattr(module, ref.attr, None)
    if factory is None:
        raise ConfigError(f"{field}: {ref.target} has no attribute {ref.attr!r}")
    if not callable(factory):
        raise ConfigError(f"{field}: {ref.text} is not a class or a function")
    out = (factory, _code_sha(ref, base, module))
    _FACTORIES[key] = out
    return out


def _rebuild(task_sha256: str, ref_text: str, kwargs: dict[str, Any]) -> Any:
    """Unpickling of a user object: rebuild it from the trusted task file (in a worker)."""
    path = trusted_path(task_sha256)
    if path is None:
        raise ConfigError(
            f"dynamics.code: {ref_text!r} is user code from a task file (sha256 "
            f"{task_sha256[:12]}) that this process was not given; pass the task file"
        )
    factory, _ = load_factory(parse_code_ref(ref_text, "dynamics.code"), Path(path).parent, "code")
    return factory(**kwargs)


def _reduce(obj: Any) -> tuple[Any, ...]:
    origin = getattr(obj, "_spt_dgpq_origin", None)
    if origin is None:  # made by user code directly, not through a task file
        return obj.__reduce_ex__(2)  # type: ignore[no-any-return]
    return (_rebuild, origin)


def make_user_object(
    factory: Callable[..., Any], kwargs: dict[str, Any], task_sha256: str, ref_text: str, field: str
) -> Any:
    """``factory(**kwargs)``, made picklable across processes as described above.

    Raises:
        ConfigError: The factory raised (its message, naming ``field``).
    """
    try:
        obj = factory(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{field}.{exc}") from None
    except (Exception, SystemExit) as exc:  # not KeyboardInterrupt
        raise ConfigError(f"{field}: {ref_text} raised {type(exc).__name__}: {exc}") from None
    try:
        obj._spt_dgpq_origin = (task_sha256, ref_text, dict(kwargs))
    except (AttributeError, TypeError):
        return obj  # __slots__ or a frozen object: it pickles by reference only
    copyreg.pickle(type(obj), _reduce)
    return obj
