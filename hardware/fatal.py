"""What a robot process does once it cannot go on: best-effort shutdown steps, and an exit by a deadline.

Zenoh runs a non-daemon Python thread per session, and the interpreter waits
for it at exit; a shutdown that stalls (a close that never returns, a save on a
dead disk, a driver stuck in a system call) would keep a silent robot alive
forever, holding its port, and systemd would never restart it. The watchdog is
a daemon thread, so it never keeps the process alive itself, and it still runs
while the interpreter waits for the others at exit.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from collections.abc import Callable
from typing import TextIO

log = logging.getLogger(__name__)

#: seconds the shutdown after a fatal error may take before the watchdog ends the process
FATAL_EXIT_S = 5.0


class RobotFatalError(Exception):
    """The robot stopped on an error it cannot run on: the process must exit non-zero (for systemd to restart it)."""


def best_effort(what: str, step: Callable[[], object], failures: list[str]) -> None:
    """Run one shutdown step; a failure is logged and appended to ``failures``, never raised."""
    try:
        step()
    except Exception as exc:
        log.error("%s failed: %s", what, exc, exc_info=not isinstance(exc, OSError))
        failures.append(f"{what} failed: {exc}")


def arm_exit_watchdog(timeout_s: float, code: int, stream: TextIO | None = None) -> threading.Thread:
    """End the process with ``os._exit(code)`` in ``timeout_s`` unless it has ended by then."""

    def expire() -> None:
        threading.Event().wait(timeout_s)
        out = stream if stream is not None else sys.stderr
        try:
            out.write(f"error: shutdown did not finish within {timeout_s:g} s; exiting with code {code}\n")
            out.flush()
        except (OSError, ValueError):  # stderr closed or broken: exit anyway
            pass
        os._exit(code)

    thread = threading.Thread(target=expire, name="exit-watchdog", daemon=True)
    thread.start()
    return thread
