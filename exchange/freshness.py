"""Freshness a recording cannot fake: sender epochs that only grow, and the receiver's order check.

Every message carries the sender's *epoch* (the header's u64 ``session`` field)
and a ``seq`` counting up from 0 within it. A sender's epoch grows across its
restarts: :func:`start_epoch` takes one past the high-water mark persisted in a
small state file (written before the first message leaves), and never less
than the wall clock in microseconds, so a lost state file is harmless while
the clock is right and a clock stepped back is harmless while the file is
there.

A receiver (:class:`SequenceTracker`) orders a sender's messages by
``(epoch, seq)`` and accepts only one above the last it accepted. Anything
recorded was sent earlier, so it sorts below the sender's live traffic: it is
refused once the receiver has heard the live sender (``replayed`` within the
epoch, ``stale_session`` from an earlier one), and when it arrives first it can
never make the live traffic look old. Without signatures, a forger can still
claim any epoch: an unsigned swarm trusts its network (docs/security.md).
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

from common.files import write_text
from exchange.messages import DecodeError

log = logging.getLogger(__name__)

#: The header field's range.
MAX_EPOCH = 2**64 - 1


def start_epoch(state_file: str | Path | None = None) -> int:
    """This start's epoch: above the persisted high-water mark and the clock; persisted before use.

    A state file that cannot be read (absent, garbage) counts as no mark. One
    that cannot be written (a full or read-only disk) is warned about and the
    epoch used anyway: a robot must not stay silent for its disk, and the clock
    still orders its restarts while it is right.
    """
    clock = time.time_ns() // 1000
    if state_file is None:
        return clock
    path = Path(state_file)
    try:
        mark = int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        mark = 0
    epoch = min(max(mark + 1, clock), MAX_EPOCH)
    try:
        write_text(path, f"{epoch}\n")
    except OSError as exc:
        log.warning("cannot keep the message epoch in %s (%s): restarts are ordered by the clock alone", path, exc)
    return epoch


class SequenceTracker:
    """The last accepted ``(epoch, seq)`` per (source, kind) and the live epoch per source; thread-safe.

    Both kinds of a sender share its epoch, so once its live poses are heard
    a recorded map of an earlier session is stale too.

    ``check`` is cheap and runs before a message is decompressed; ``record``
    checks again and stores, so two threads racing with the same message let
    only one through.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last: dict[tuple[int, int], tuple[int, int]] = {}
        self._live: dict[int, int] = {}

    def __len__(self) -> int:
        return len(self._last)

    def check(self, source_id: int, kind: int, epoch: int, seq: int) -> None:
        """Raise ``DecodeError`` unless ``(epoch, seq)`` is above the last accepted one."""
        with self._lock:
            self._check(source_id, kind, epoch, seq)

    def record(self, source_id: int, kind: int, epoch: int, seq: int) -> None:
        """Check again and remember a fully decoded message."""
        with self._lock:
            self._check(source_id, kind, epoch, seq)
            self._last[(source_id, kind)] = (epoch, seq)
            self._live[source_id] = epoch

    def _check(self, source_id: int, kind: int, epoch: int, seq: int) -> None:
        live = self._live.get(source_id)
        if live is not None and epoch < live:
            raise DecodeError("stale_session", f"source {source_id} epoch {epoch} < live epoch {live}")
        last = self._last.get((source_id, kind))
        if last is not None and epoch == last[0] and seq <= last[1]:
            raise DecodeError("replayed", f"source {source_id} seq {seq} <= last {last[1]}")
