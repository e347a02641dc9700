"""The YDLidar X4 on its serial port: one ``Scan`` per revolution, in the robot's REP-103 frame.

* The motor is switched by the DTR line (the SDK raises DTR to start the motor and
  clears it on connect): DTR asserted = motor on. pyserial asserts DTR when it opens
  a port, so the driver opens with DTR cleared and sets it explicitly.

Frame: the X4 measures clockwise (seen from above) from its forward direction, 0 deg.
Scans are produced in REP-103 (counter-clockwise positive, x forward) of the robot:
``theta = radians(mount_yaw_deg - lidar_angle)``. Beams are resampled into
``beams`` equal bins over 360 degrees, beam ``i`` centred on ``-pi + i * 2pi/beams``;
a bin keeps its nearest return, a bin without one is NaN (no return).
"""

from __future__ import annotations

import errno
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import serial
from pydantic import BaseModel, ConfigDict, Field

from common.types import Scan
from hardware.serial_port import open_port, read_chunk, send_last_words
from hardware.ydlidar.protocol import (
    CMD_DEVICE_INFO,
    CMD_HEALTH,
    CMD_START_SCAN,
    CMD_STOP,
    HEALTH_ERROR,
    MODE_CONTINUOUS,
    MODE_SINGLE,
    RESPONSE_SYNC,
    TYPE_DEVICE_INFO,
    TYPE_HEALTH,
    TYPE_SCAN,
    DeviceInfo,
    Health,
    ResponseHeader,
    ScanPacket,
    ScanPacketParser,
    YdlidarError,
)

log = logging.getLogger(__name__)


class X4Config(BaseModel):
    model_config = ConfigDict(extra="forbid")

    port: str = Field("/dev/ttyUSB0", description="serial device of the lidar")
    baudrate: int = Field(128000, description="the X4 talks at 128000 baud")
    beams: int = Field(720, ge=8, description="equal angular bins over 360 deg")
    range_min: float = Field(0.12, description="closer readings are invalid [m]")
    range_max: float = Field(10.0, description="farther readings are no return [m]")
    mount_yaw_deg: float = Field(0.0, description="lidar 0 deg direction in the robot frame, CCW")
    motor_spinup_s: float = Field(0.5, description="wait after starting the motor before scanning [s]")
    read_timeout_s: float = Field(0.05, description="one serial read waits at most this long [s]")
    command_timeout_s: float = Field(1.0, description="a command's reply must come within this [s]")
    stall_timeout_s: float = Field(2.0, description="no bytes for this long while scanning = link lost")


MAX_REVOLUTION_SAMPLES = 4096
"""The X4 samples at 5 kHz and turns at 6-12 Hz: 420-830 samples a revolution. More means lost start packets."""


class RevolutionAssembler:
    """Packets → one ``Scan`` per revolution, emitted when the next start packet arrives.

    Samples go into fixed arrays of ``MAX_REVOLUTION_SAMPLES``: a revolution that
    outgrows them (its next start packet lost, or a stream without any) is dropped
    and counted, and packets are orphans until the next start packet.
    """

    def __init__(self, config: X4Config) -> None:
        self._config = config
        self._angles = np.empty(MAX_REVOLUTION_SAMPLES)
        self._distances = np.empty(MAX_REVOLUTION_SAMPLES)
        self._samples = 0
        self._stamp: float | None = None
        self.revolutions = 0
        self.orphan_packets = 0  # before the first start packet, or after a dropped revolution
        self.overlong_revolutions = 0
        self.frequency_hz: float | None = None

    @property
    def pending_samples(self) -> int:
        return self._samples

    def add(self, packet: ScanPacket, stamp: float) -> Scan | None:
        if packet.start:
            scan = self._scan() if self._stamp is not None else None
            self._samples, self._stamp = 0, stamp
            self._append(packet)
            self.frequency_hz = packet.frequency_hz
            return scan
        if self._stamp is None:
            self.orphan_packets += 1
        elif not self._append(packet):
            self.overlong_revolutions += 1
            self._samples, self._stamp = 0, None
        return None

    def _append(self, packet: ScanPacket) -> bool:
        """Add the packet's samples; False when they do not fit."""
        start, end = self._samples, self._samples + len(packet.distances_mm)
        if end > MAX_REVOLUTION_SAMPLES:
            return False
        self._angles[start:end] = packet.angles_deg
        self._distances[start:end] = packet.distances_mm
        self._samples = end
        return True

    def _scan(self) -> Scan:
        cfg = self._config
        angles = self._angles[: self._samples]
        ranges = self._distances[: self._samples] / 1000.0
        ok = (ranges >= cfg.range_min) & (ranges <= cfg.range_max)
        theta = np.radians(cfg.mount_yaw_deg - angles[ok])
        increment = 2.0 * math.pi / cfg.beams
        bins = np.rint((theta + math.pi) / increment).astype(np.int64) % cfg.beams
        r = ranges[ok]
        order = np.argsort(-r)  # nearest written last, so it wins its bin
        out = np.full(cfg.beams, np.nan)
        out[bins[order]] = r[order]
        self.revolutions += 1
        return Scan(self._stamp, out, -math.pi, increment, cfg.range_min, cfg.range_max)


@dataclass(frozen=True, slots=True)
class X4Stats:
    """Counters of the current session (since the last ``open()``)."""

    revolutions: int
    packets: int
    bad_checksums: int
    malformed: int
    discarded_bytes: int
    frequency_hz: float | None
    motor_line: bool
    overlong_revolutions: int


class YdlidarX4:
    """The X4 on a serial port.

    ``open()`` stops any running scan, checks device info and health, starts the motor
    and the scan; ``scans()`` yields revolutions until ``close()`` (callable from any
    thread) and raises ``YdlidarError`` when the link is lost or goes silent. To
    reconnect, ``close()`` and ``open()`` again (the caller chooses the back-off).
    """

    def __init__(self, config: X4Config | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config or X4Config()
        self._clock = clock
        self._serial: serial.SerialBase | None = None
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._parser = ScanPacketParser()
        self._assembler = RevolutionAssembler(self.config)
        self._motor_line = True
        self.device_info: DeviceInfo | None = None
        self.health: Health | None = None

    def __enter__(self) -> YdlidarX4:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def stats(self) -> X4Stats:
        p, a = self._parser, self._assembler
        return X4Stats(
            a.revolutions, p.packets, p.bad_checksums, p.malformed, p.discarded_bytes,
            a.frequency_hz, self._motor_line, a.overlong_revolutions,
        )

    def open(self) -> None:
        cfg = self.config
        self.close()
        self._closing.clear()
        self._parser = ScanPacketParser()
        self._assembler = RevolutionAssembler(cfg)
        ser = open_port(cfg.port, cfg.baudrate, cfg.read_timeout_s, YdlidarError, "lidar", dtr=False)  # DTR starts the motor
        self._serial = ser
        try:
            ser.write(CMD_STOP)
            time.sleep(0.01)
            ser.reset_input_buffer()
            self.device_info = DeviceInfo.parse(self._query(CMD_DEVICE_INFO, TYPE_DEVICE_INFO))
            self.health = Health.parse(self._query(CMD_HEALTH, TYPE_HEALTH))
            if self.health.status == HEALTH_ERROR:
                raise YdlidarError(f"lidar reports error code {self.health.error_code:#06x}")
            self._set_motor(True)
            time.sleep(cfg.motor_spinup_s)
            ser.write(CMD_START_SCAN)
            header = self._read_header(self._clock() + cfg.command_timeout_s)
            if header.type_code != TYPE_SCAN or header.mode != MODE_CONTINUOUS:
                raise YdlidarError(f"unexpected reply to start scan: {header}")
        except (serial.SerialException, OSError) as exc:
            self.close()
            raise YdlidarError(f"lidar link failed on {cfg.port}: {exc}") from exc
        except YdlidarError:
            self.close()
            raise
        log.info("lidar %s scanning (model %s)", cfg.port, self.device_info.model)

    def scans(self) -> Iterator[Scan]:
        ser = self._serial
        if ser is None:
            raise YdlidarError("lidar is not open")
        last_data = self._clock()
        while not self._closing.is_set():
            chunk = read_chunk(ser, self._closing, YdlidarError, "lidar", self.config.port)
            if chunk is None:
                return
            now = self._clock()
            if not chunk:
                if now - last_data > self.config.stall_timeout_s:
                    raise YdlidarError(f"no data from lidar on {self.config.port} for {now - last_data:.1f} s")
                continue
            last_data = now
            for packet in self._parser.feed(chunk):
                scan = self._assembler.add(packet, now)
                if scan is not None:
                    yield scan

    def close(self) -> None:
        """Stop scanning and the motor, release the port; safe from any thread, idempotent."""
        self._closing.set()
        with self._lock:
            ser, self._serial = self._serial, None
            if ser is None:
                return
            send_last_words(ser, CMD_STOP)
            try:
                self._set_motor(False, ser)
            except YdlidarError:
                pass
            ser.close()

    def _set_motor(self, on: bool, ser: serial.SerialBase | None = None) -> None:
        ser = ser or self._serial
        try:
            ser.dtr = on
        except OSError as exc:
            if exc.errno not in (errno.ENOTTY, errno.EINVAL):
                raise YdlidarError(f"cannot switch the lidar motor: {exc}") from exc
            if self._motor_line:
                log.warning("%s has no DTR line: the lidar motor cannot be switched", self.config.port)
            self._motor_line = False

    def _query(self, command: bytes, type_code: int) -> bytes:
        deadline = self._clock() + self.config.command_timeout_s
        self._serial.write(command)
        header = self._read_header(deadline)
        if header.type_code != type_code or header.mode != MODE_SINGLE:
            raise YdlidarError(f"unexpected reply to {command.hex(' ')}: {header}")
        return self._read_exactly(header.length, deadline)

    def _read_header(self, deadline: float) -> ResponseHeader:
        window = bytearray()
        while True:
            window += self._read_exactly(1, deadline)
            if window == RESPONSE_SYNC:
                return ResponseHeader.parse(RESPONSE_SYNC + self._read_exactly(5, deadline))
            del window[:-1]

    def _read_exactly(self, n: int, deadline: float) -> bytes:
        data = bytearray()
        while len(data) < n:
            if self._clock() > deadline:
                raise YdlidarError(
                    f"no answer from lidar on {self.config.port} (wrong port or baud rate?)"
                )
            data += self._serial.read(n - len(data))
        return bytes(data)
