"""The live status line: scan rate, keyframes, maps in and accepted, peers, devices."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


class ScanRate:
    """Scans per second over the last ``window_s`` (shorter right after the start); 0 when scans stop."""

    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self._stamps: deque[float] = deque()
        self._first: float | None = None

    def add(self, stamp: float) -> None:
        self._first = stamp if self._first is None else self._first
        self._stamps.append(stamp)

    def rate(self, now: float) -> float:
        while self._stamps and self._stamps[0] <= now - self.window_s:
            self._stamps.popleft()
        if self._first is None:
            return 0.0
        span = min(self.window_s, now - self._first)
        return len(self._stamps) / span if span > 0 else 0.0


@dataclass(frozen=True)
class Status:
    """What the live status line shows."""

    robot_id: int
    uptime_s: float
    scan_rate_hz: float
    keyframes: int
    maps_received: int
    maps_accepted: int
    peers: int
    devices: dict[str, bool]  # name → up


def format_status(s: Status) -> str:
    devices = " ".join(f"{name} {'up' if up else 'DOWN'}" for name, up in s.devices.items())
    return (
        f"robot {s.robot_id} {s.uptime_s:6.0f} s | scans {s.scan_rate_hz:4.1f} Hz | keyframes {s.keyframes} | "
        f"maps in {s.maps_received} accepted {s.maps_accepted} | peers {s.peers} | {devices}"
    )
