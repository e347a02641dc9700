"""Output files that a crash never leaves half-written.

Every file the project writes goes through :func:`replace_atomically`: the new
content is written beside the target under a hidden name, flushed to disk, and
renamed over the target, so a reader (or a run killed mid-write) sees the old
file or the new one, never a torn one.

A pair of files where one names the other (a map_server YAML and its image)
needs more: each new image gets a new name, ``<stem>.<n><suffix>``
(:func:`write_new_version`), the naming file is replaced after it, and old
versions are removed only then (:func:`remove_old_versions`), so a reader of
the naming file finds the very image it names, never a newer one.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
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


def write_new_version(path: str | Path, data: bytes) -> Path:
    """``data`` as ``<stem>.<n><suffix>`` beside ``path`` (``n`` one past the highest there), atomically; returns it."""
    path = Path(path)
    versions = _versions(path)
    n = max(versions, default=0) + 1
    return write_bytes(path.with_name(f"{path.stem}.{n}{path.suffix}"), data)


def remove_old_versions(path: str | Path, keep: int = 2) -> None:
    """Remove all but the newest ``keep`` (at least 1) versions of ``path``; an unversioned ``path`` is version 0.

    Keeping the previous version too lets a reader that read the old names file
    a moment ago still open the image it named.
    """
    path = Path(path)
    versions = _versions(path)
    for n in sorted(versions)[: -max(keep, 1)]:
        with contextlib.suppress(FileNotFoundError):
            versions[n].unlink()
    _fsync_directory(path.parent)


def _versions(path: Path) -> dict[int, Path]:
    """The versions of ``path`` in its folder by number; ``path`` itself, unversioned, is 0."""
    pattern = re.compile(rf"{re.escape(path.stem)}\.(\d+){re.escape(path.suffix)}")
    found = {0: path} if path.exists() else {}
    with contextlib.suppress(FileNotFoundError):
        for entry in path.parent.iterdir():
            match = pattern.fullmatch(entry.name)
            if match:
                found[int(match.group(1))] = entry
    return found


def _fsync_directory(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system lets a directory be opened
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
