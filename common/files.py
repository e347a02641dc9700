"""Output files that a crash never leaves half-written.

Every file the project writes goes through :func:`replace_atomically`: the new
content is written beside the target under a hidden name, flushed to disk, and
renamed over the target, so a reader (or a run killed mid-write) sees the old
file or the new one, never a torn one.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable
from pathlib import Path


def replace_atomically(path: str | Path, write: Callable[[Path], object]) -> Path:
    """``write(staged)`` to a hidden sibling of ``path``, fsync it, rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    staged = path.with_name(f".{path.name}.partial")
    try:
        write(staged)
        with open(staged, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(staged, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            staged.unlink()
    _fsync_directory(path.parent)
    return path


def write_bytes(path: str | Path, data: bytes) -> Path:
    return replace_atomically(path, lambda p: p.write_bytes(data))


def write_text(path: str | Path, text: str) -> Path:
    return replace_atomically(path, lambda p: p.write_text(text))


def write_json(path: str | Path, data: object) -> Path:
    return write_text(path, json.dumps(data, indent=1) + "\n")


def _fsync_directory(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system lets a directory be opened
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
