"""A fake YDLidar X4: device info, health, and scans of a ``SegmentWorld`` in the real packet format."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from pydantic import BaseModel, Field

from common.types import Pose2
from hardware import ydlidar
from hardware.fakes.link import FakeSerialDevice, FaultConfig
from hardware.fakes.world import SegmentWorld


class FakeX4Config(BaseModel):
    frequency_hz: float = 10.0
    samples_per_revolution: int = Field(500, ge=8)
    samples_per_packet: int = Field(40, ge=1, le=255)
    max_range: float = 10.0  # beyond: distance 0 (no return)
    model: int = 6


class FakeX4(FakeSerialDevice):
    """Answers device info and health; scanning, sends a revolution of packets every 1/f s.

    ``pose`` gives the lidar's world pose (x forward along its 0 deg); samples are laid
    out at first-level (uncorrected) angles and measured at the corrected angle, as
    the real sensor's optics do, so a correct decoder recovers the true geometry.
    """

    def __init__(
        self,
        world: SegmentWorld | None = None,
        pose: Callable[[], Pose2] = lambda: Pose2(0.0, 0.0, 0.0),
        config: FakeX4Config | None = None,
        link_path: str | None = None,
        faults: FaultConfig | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(link_path, faults, seed)
        self.world = world or SegmentWorld.room_with_box()
        self.pose = pose
        self.config = config or FakeX4Config()
        self.commands: list[bytes] = []
        self.revolutions_sent = 0
        self._rx = bytearray()
        self._reset()

    @property
    def scanning(self) -> bool:
        return self._scanning

    def _reset(self) -> None:
        self._scanning = False
        self._queue: list[tuple[float, bytes]] = []
        self._next_revolution = 0.0
        self._rx = bytearray()

    def _on_bytes(self, data: bytes) -> None:
        self._rx += data
        while len(self._rx) >= 2:
            if self._rx[0] != 0xA5:
                del self._rx[0]
                continue
            command = bytes(self._rx[:2])
            del self._rx[:2]
            self.commands.append(command)
            self._command(command)

    def _command(self, command: bytes) -> None:
        header = ydlidar.ResponseHeader
        if command == ydlidar.CMD_START_SCAN:
            self.link.write(header(5, ydlidar.MODE_CONTINUOUS, ydlidar.TYPE_SCAN).encode())
            self._scanning, self._queue, self._next_revolution = True, [], time.monotonic()
        elif command == ydlidar.CMD_STOP:
            self._scanning, self._queue = False, []
        elif command == ydlidar.CMD_DEVICE_INFO and not self._scanning:
            content = bytes([self.config.model, 1, 5, 1]) + bytes(range(16))
            self.link.write(header(20, ydlidar.MODE_SINGLE, ydlidar.TYPE_DEVICE_INFO).encode() + content)
        elif command == ydlidar.CMD_HEALTH and not self._scanning:
            self.link.write(header(3, ydlidar.MODE_SINGLE, ydlidar.TYPE_HEALTH).encode() + bytes(3))

    def _tick(self, now: float) -> None:
        if not self._scanning:
            return
        if not self._queue and now >= self._next_revolution:
            t0 = max(self._next_revolution, now - 0.5 / self.config.frequency_hz)  # never catch up in a burst
            self._queue = self._revolution(t0)
            self._next_revolution = t0 + 1.0 / self.config.frequency_hz
        while self._queue and self._queue[0][0] <= now:
            self._emit(self._queue.pop(0)[1])

    def _revolution(self, t0: float) -> list[tuple[float, bytes]]:
        cfg = self.config
        n, per = cfg.samples_per_revolution, cfg.samples_per_packet
        raw = np.arange(n) * (360.0 / n)  # first-level angles, clockwise
        distances = self._measure(raw)
        period = 1.0 / cfg.frequency_hz
        chunks = [(0, 1)] + [(i, min(i + per, n)) for i in range(1, n, per)]
        out = []
        for k, (a, b) in enumerate(chunks):
            packet = ydlidar.encode_scan_packet(k == 0, raw[a], raw[b - 1], distances[a:b], cfg.frequency_hz)
            if self._corrupt_next():
                packet = packet[:8] + bytes([packet[8] ^ 0x5A]) + packet[9:]
            out.append((t0 + period * a / n, packet))
        self.revolutions_sent += 1
        return out

    def _measure(self, raw_cw_deg: np.ndarray) -> np.ndarray:
        pose = self.pose()

        def distance_mm(cw_deg: np.ndarray) -> np.ndarray:
            return self.world.ranges(pose, pose.theta - np.radians(cw_deg)) * 1000.0

        d = distance_mm(raw_cw_deg)
        for _ in range(3):  # the sample lies at raw + correction(d), which depends on d
            d = distance_mm(raw_cw_deg + ydlidar.angle_correction_deg(np.where(np.isfinite(d), d, 0.0)))
        d[~np.isfinite(d) | (d > self.config.max_range * 1000.0)] = 0.0
        return np.minimum(d, ydlidar.MAX_DISTANCE_MM)
