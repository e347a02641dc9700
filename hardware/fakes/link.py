"""The device side of a fake serial device: a pseudo-terminal, a device thread, injected faults."""

from __future__ import annotations

import os
import random
import select
import threading
import time
import tty
from pathlib import Path

from pydantic import BaseModel, Field


class FaultConfig(BaseModel):
    garbage_rate: float = Field(0.0, ge=0, le=1, description="chance of random bytes before a packet")
    corrupt_rate: float = Field(0.0, ge=0, le=1, description="chance a packet carries a wrong checksum")
    split_writes: bool = Field(False, description="write packets in random small pieces")


class PtyLink:
    """The device side of a pseudo-terminal; ``path`` is what a driver opens."""

    def __init__(self, link_path: str | None = None) -> None:
        self._link = Path(link_path) if link_path else None
        self._master: int | None = None
        self._slave: int | None = None
        self.slave_name = ""
        self.dropped_bytes = 0  # written while nobody read: a UART loses them too

    @property
    def path(self) -> str:
        return str(self._link) if self._link else self.slave_name

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def plug(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.slave_name = os.ttyname(self._slave)
        if self._link:
            tmp = self._link.with_name(self._link.name + ".tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.slave_name)
            tmp.replace(self._link)

    def unplug(self) -> None:
        if self._link:
            self._link.unlink(missing_ok=True)
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None

    def read(self, timeout: float) -> bytes:
        master = self._master
        if master is None:
            time.sleep(timeout)
            return b""
        try:
            ready, _, _ = select.select([master], [], [], timeout)
            return os.read(master, 4096) if ready else b""
        except (BlockingIOError, OSError, ValueError):
            return b""

    def write(self, data: bytes) -> None:
        try:
            sent = os.write(self._master, data) if self._master is not None else 0
        except (BlockingIOError, OSError):
            sent = 0
        self.dropped_bytes += len(data) - sent


class FakeSerialDevice:
    """A device thread on a ``PtyLink``: bytes in → ``_on_bytes``, a ``_tick`` every few ms."""

    TICK_S = 0.002

    def __init__(self, link_path: str | None, faults: FaultConfig | None, seed: int) -> None:
        self.link = PtyLink(link_path)
        self.faults = faults or FaultConfig()
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self.packets_sent = 0
        self.corrupted = 0
        self.garbage_bursts = 0

    @property
    def path(self) -> str:
        return self.link.path

    def __enter__(self) -> FakeSerialDevice:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        self.link.plug()
        self._running.set()
        self._thread = threading.Thread(target=self._loop, name=type(self).__name__, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running.clear()
        if self._thread:
            self._thread.join(timeout=2.0)
        with self._lock:
            self.link.unplug()

    def unplug(self) -> None:
        """Like pulling the USB cable: the driver's port dies and the path disappears."""
        with self._lock:
            self.link.unplug()
            self._reset()

    def replug(self) -> None:
        with self._lock:
            self.link.plug()

    def _loop(self) -> None:
        while self._running.is_set():
            data = self.link.read(self.TICK_S)
            with self._lock:
                if data:
                    self._on_bytes(data)
                self._tick(time.monotonic())

    def _corrupt_next(self) -> bool:
        if self._rng.random() < self.faults.corrupt_rate:
            self.corrupted += 1
            return True
        return False

    def _emit(self, packet: bytes) -> None:
        f = self.faults
        if self._rng.random() < f.garbage_rate:
            self.garbage_bursts += 1
            packet = self._rng.randbytes(self._rng.randint(1, 24)) + packet
        self.packets_sent += 1
        if not f.split_writes:
            self.link.write(packet)
            return
        i = 0
        while i < len(packet):
            n = self._rng.randint(1, 7)
            self.link.write(packet[i : i + n])
            i += n
            if self._rng.random() < 0.2:
                time.sleep(0.0002)  # let the reader see a partial packet

    def _on_bytes(self, data: bytes) -> None:
        raise NotImplementedError

    def _tick(self, now: float) -> None:
        raise NotImplementedError

    def _reset(self) -> None:
        """State lost when the device loses power."""
