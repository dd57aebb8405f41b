"""Tests for :mod:`spt_dgpq._io` (atomic writes; the other guarantees: test_reliability.py)."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from spt_dgpq import _io
from spt_dgpq._io import atomic_write_bytes, atomic_write_json, atomic_write_text

WRITERS: list[tuple[str, Callable[[Path], Path]]] = [
    ("bytes", lambda p: atomic_write_bytes(p, b"new contents")),
    ("text", lambda p: atomic_write_text(p, "new contents")),
    ("json", lambda p: atomic_write_json(p, {"new": True})),
]


def _leftovers(folder: Path, name: str) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name != name)


def test_atomic_write_bytes_roundtrip(tmp_path: Path) -> None:
    p = tmp_path / "f.bin"
    out = atomic_write_bytes(p, b"\x00\x01abc")
    assert out == p
    assert p.read_bytes() == b"\x00\x01abc"
    atomic_write_bytes(p, b"second")  # overwrites
    assert p.read_bytes() == b"second"
    assert _leftovers(tmp_path, "f.bin") == []


def test_atomic_write_text_is_utf8(tmp_path: Path) -> None:
    p = tmp_path / "t.txt"
    atomic_write_text(p, "γ = 0.95 — ε")
    assert p.read_bytes() == "γ = 0.95 — ε".encode()


def test_atomic_write_json_sorted_indented_newline(tmp_path: Path) -> None:
    p = tmp_path / "c.json"
    atomic_write_json(p, {"b": 1, "a": [1, 2]})
    text = p.read_text(encoding="utf-8")
    assert text.endswith("\n")
    assert text.index('"a"') < text.index('"b"')
    assert json.loads(text) == {"a": [1, 2], "b": 1}
    assert "\n  " in text  # indented


def test_accepts_str_paths(tmp_path: Path) -> None:
    out = atomic_write_text(str(tmp_path / "s.txt"), "x")
    assert isinstance(out, Path)
    assert out.read_text() == "x"


@pytest.mark.parametrize(("kind", "writer"), WRITERS, ids=[w[0] for w in WRITERS])
def test_creates_parent_directories(
    tmp_path: Path, kind: str, writer: Callable[[Path], Path]
) -> None:
    p = tmp_path / "a" / "b" / "c" / f"out.{kind}"
    writer(p)
    assert p.is_file()


@pytest.mark.parametrize(("kind", "writer"), WRITERS, ids=[w[0] for w in WRITERS])
def test_failed_replace_keeps_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kind: str, writer: Callable[[Path], Path]
) -> None:
    p = tmp_path / "target"
    p.write_bytes(b"old contents")

    def boom(*args: Any, **kwargs: Any) -> None:
        raise OSError("simulated crash before rename")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="simulated crash"):
        writer(p)
    assert p.read_bytes() == b"old contents"
    assert _leftovers(tmp_path, "target") == []  # the temporary file was removed


@pytest.mark.parametrize(("kind", "writer"), WRITERS, ids=[w[0] for w in WRITERS])
def test_failed_fsync_keeps_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kind: str, writer: Callable[[Path], Path]
) -> None:
    """A failure midway (data partly written, not yet renamed) leaves the old file."""
    p = tmp_path / "target"
    p.write_bytes(b"old contents")

    def boom(fd: int) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        writer(p)
    assert p.read_bytes() == b"old contents"
    assert _leftovers(tmp_path, "target") == []


def test_keyboard_interrupt_midway_keeps_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    p = tmp_path / "target"
    p.write_bytes(b"old")

    def interrupt(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", interrupt)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_bytes(p, b"new")
    assert p.read_bytes() == b"old"
    assert _leftovers(tmp_path, "target") == []


def test_unserialisable_json_leaves_old_file(tmp_path: Path) -> None:
    p = tmp_path / "c.json"
    atomic_write_json(p, {"ok": 1})
    with pytest.raises(TypeError):
        atomic_write_json(p, {"bad": object()})
    assert json.loads(p.read_text()) == {"ok": 1}
    assert _leftovers(tmp_path, "c.json") == []


def test_no_old_file_and_failure_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def boom(*args: Any, **kwargs: Any) -> None:
        raise OSError("nope")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_bytes(tmp_path / "new.bin", b"x")
    assert list(tmp_path.iterdir()) == []


def test_module_exports() -> None:
    assert {"atomic_write_bytes", "atomic_write_json", "atomic_write_text"} <= set(_io.__all__)
    assert all(hasattr(_io, name) for name in _io.__all__)
