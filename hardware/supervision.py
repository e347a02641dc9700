"""Supervision of the drivers: each on its own thread, reconnected with exponential back-off when it dies."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from hardware.robot_config import ReconnectConfig

log = logging.getLogger(__name__)


class Backoff:
    """Waits between reconnection attempts: initial, ×factor after each failure, capped; reset on success."""

    def __init__(self, config: ReconnectConfig) -> None:
        self.config = config
        self._next = config.initial_s

    def next(self) -> float:
        wait = self._next
        self._next = min(self._next * self.config.factor, self.config.max_s)
        return min(wait, self.config.max_s)

    def reset(self) -> None:
        self._next = self.config.initial_s


class DeviceLink:
    """One driver on its own thread: open, stream items into ``out``, reconnect with back-off.

    ``stream`` raises one of ``errors`` when the device dies; the link closes it,
    waits the next back-off interval and opens it again, until ``stop`` is set.
    ``out`` is bounded: when the main loop falls behind, the oldest item is dropped.
    """

    def __init__(
        self,
        name: str,
        open_: Callable[[], None],
        stream: Callable[[], Iterator[Any]],
        close: Callable[[], None],
        errors: tuple[type[Exception], ...],
        reconnect: ReconnectConfig,
        stop: threading.Event,
        maxsize: int = 64,
    ) -> None:
        self.name = name
        self._open, self._stream, self._close, self._errors = open_, stream, close, errors
        self._backoff = Backoff(reconnect)
        self._stop = stop
        self.out: queue.Queue = queue.Queue(maxsize=maxsize)
        self.up = False
        self.sessions = 0  # successful opens
        self.failures = 0  # failed opens and lost links
        self.dropped = 0
        self.last_error: str | None = None
        self._thread = threading.Thread(target=self._run, name=f"{name}-link", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout: float) -> None:
        if self._thread.ident is not None:  # started
            self._thread.join(timeout)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._open()
            except self._errors as exc:
                self._failed(exc)
                continue
            self.sessions += 1
            self.up = True
            self._backoff.reset()
            log.info("%s up", self.name)
            try:
                for item in self._stream():
                    self._put(item)
                    if self._stop.is_set():
                        break
            except self._errors as exc:
                self.up = False
                self._close()
                self._failed(exc)
                continue
            self.up = False
            self._close()

    def _failed(self, exc: Exception) -> None:
        self.failures += 1
        self.last_error = str(exc)
        wait = self._backoff.next()
        log.warning("%s down: %s (retrying in %.1f s)", self.name, exc, wait)
        self._stop.wait(wait)

    def _put(self, item: Any) -> None:
        while True:
            try:
                self.out.put_nowait(item)
                return
            except queue.Full:
                try:
                    self.out.get_nowait()
                    self.dropped += 1
                except queue.Empty:
                    pass

    def drain(self) -> list[Any]:
        items = []
        while True:
            try:
                items.append(self.out.get_nowait())
            except queue.Empty:
                return items

    def summary(self) -> dict[str, Any]:
        return {
            "up": self.up,
            "sessions": self.sessions,
            "failures": self.failures,
            "dropped": self.dropped,
            "last_error": self.last_error,
        }


def detection_stream(detector, interval_s: float, stall_timeout_s: float, stop: threading.Event, error: type[Exception]):
    """Poll ``detector`` every ``interval_s``; a camera without frames for ``stall_timeout_s`` is lost."""
    last_frame = time.monotonic()
    while not stop.is_set():
        detection = detector.poll(timeout_s=interval_s)
        now = time.monotonic()
        if detection is None:
            if now - last_frame > stall_timeout_s:
                raise error(f"no camera frame for {now - last_frame:.1f} s")
            continue
        last_frame = now
        yield detection
        stop.wait(max(0.0, interval_s - (time.monotonic() - now)))
