"""The Sphero RVR device: the commands a robot needs, and the driver that sends them over a serial port.

Targets: (port << 4) | node, node 1 = Nordic (BT) processor, node 2 = ST processor;
Sphero's own micro:bit library addresses them as ``0x11`` / ``0x12`` with source ``0x01``.

Commands used (device / command): power wake 13/0D (Nordic); drive raw motors 16/01,
reset yaw 16/06, custom control-system timeout 16/22 (uint16 ms), tank drive
normalised 16/33 (two int8), restore the default timeout 16/43 (ST); set all LEDs
1A/1A (uint32 mask + one byte per set bit, Nordic); sensor reset locator 18/13,
configure / start (uint16 period ms) / stop / clear streaming 18/39..3C and the
streaming data notification 18/3D (ST).
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from enum import IntEnum

import serial
from pydantic import BaseModel, ConfigDict, Field

from common.types import Odometry
from hardware.rvr.framing import Flag, RvrError, RvrPacket, RvrPacketParser
from hardware.rvr.streaming import STREAMED, OdometryDecoder
from hardware.serial_port import open_port, read_chunk, send_last_words

log = logging.getLogger(__name__)

HOST_ID = 0x01


class Processor(IntEnum):
    NORDIC = 0x11
    ST = 0x12


class Device(IntEnum):
    POWER = 0x13
    DRIVE = 0x16
    SENSOR = 0x18
    IO = 0x1A


@dataclass(frozen=True, slots=True)
class CommandId:
    device: int
    command: int
    target: Processor  # the processor that implements it


WAKE = CommandId(Device.POWER, 0x0D, Processor.NORDIC)
RAW_MOTORS = CommandId(Device.DRIVE, 0x01, Processor.ST)
RESET_YAW = CommandId(Device.DRIVE, 0x06, Processor.ST)
SET_CONTROL_TIMEOUT = CommandId(Device.DRIVE, 0x22, Processor.ST)
TANK_NORMALIZED = CommandId(Device.DRIVE, 0x33, Processor.ST)
RESTORE_CONTROL_TIMEOUT = CommandId(Device.DRIVE, 0x43, Processor.ST)
RESET_LOCATOR = CommandId(Device.SENSOR, 0x13, Processor.ST)
CONFIGURE_STREAMING = CommandId(Device.SENSOR, 0x39, Processor.ST)
START_STREAMING = CommandId(Device.SENSOR, 0x3A, Processor.ST)
STOP_STREAMING = CommandId(Device.SENSOR, 0x3B, Processor.ST)
CLEAR_STREAMING = CommandId(Device.SENSOR, 0x3C, Processor.ST)
STREAMING_DATA = CommandId(Device.SENSOR, 0x3D, Processor.ST)  # asynchronous notification
SET_ALL_LEDS = CommandId(Device.IO, 0x1A, Processor.NORDIC)


class ErrorCode(IntEnum):
    SUCCESS = 0x00
    BAD_DID = 0x01
    BAD_CID = 0x02
    NOT_YET_IMPLEMENTED = 0x03
    RESTRICTED = 0x04
    BAD_DATA_LENGTH = 0x05
    FAILED = 0x06
    BAD_DATA_VALUE = 0x07
    BUSY = 0x08
    BAD_TID = 0x09
    TARGET_UNAVAILABLE = 0x0A


class RawMotorMode(IntEnum):
    OFF = 0
    FORWARD = 1
    REVERSE = 2


ALL_LEDS_MASK = 0x3FFFFFFF  # the 30 RGB channels (10 LEDs); bit 30 is the white undercarriage light
ALL_LEDS_COUNT = 10


class RvrConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    port: str = Field("/dev/ttyS0", description="serial device of the RVR (the Pi's UART)")
    baudrate: int = Field(115200, description="the RVR talks at 115200 baud")
    stream_period_ms: int = Field(50, ge=33, description="the RVR streams no faster than every 33 ms")
    control_timeout_ms: int = Field(
        500, ge=0, description="motors stop when no drive command arrives for this long"
    )
    leds_red: bool = Field(True, description="all LEDs red, so the other robots' cameras see this one")
    wake_delay_s: float = Field(2.0, description="the RVR needs about 2 s after wake-up")
    reply_timeout_s: float = Field(1.0, description="a request's reply must come within this [s]")
    request_retries: int = Field(2, ge=0, description="set-up commands are resent when a reply is lost")
    read_timeout_s: float = Field(0.05, description="one serial read waits at most this long [s]")
    stall_timeout_s: float = Field(2.0, description="no packet for this long while streaming = link lost")


@dataclass(frozen=True, slots=True)
class RvrStats:
    """Counters of the current session (since the last ``open()``)."""

    odometry: int
    packets: int
    bad_checksums: int
    malformed: int
    discarded_bytes: int
    invalid_stream_samples: int
    error_replies: dict[tuple[int, int], int] = field(default_factory=dict)


class SpheroRvr:
    """The RVR on a serial port.

    ``open()`` wakes the robot and starts odometry streaming; ``odometry()`` yields
    ``Odometry`` until ``close()`` and raises ``RvrError`` when the link is lost or goes
    silent (an RVR that fell asleep). Drive and LED commands are thread-safe and can be
    sent from any thread while another one iterates. To reconnect, ``open()`` again.
    """

    def __init__(self, config: RvrConfig | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config or RvrConfig()
        self._clock = clock
        self._serial: serial.SerialBase | None = None
        self._write_lock = threading.Lock()
        self._closing = threading.Event()
        self._sequence = 0
        self._parser = RvrPacketParser()
        self._decoder = OdometryDecoder()
        self._error_replies: dict[tuple[int, int], int] = {}

    def __enter__(self) -> SpheroRvr:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def stats(self) -> RvrStats:
        p = self._parser
        return RvrStats(
            self._decoder.samples, p.packets, p.bad_checksums, p.malformed, p.discarded_bytes,
            self._decoder.invalid, dict(self._error_replies),
        )

    def open(self) -> None:
        cfg = self.config
        self.close()
        self._closing.clear()
        self._parser = RvrPacketParser()
        self._decoder = OdometryDecoder()
        self._error_replies = {}
        ser = open_port(cfg.port, cfg.baudrate, cfg.read_timeout_s, RvrError, "RVR")
        self._serial = ser
        try:
            ser.reset_input_buffer()
            self._request(WAKE)
            time.sleep(cfg.wake_delay_s)
            if cfg.leds_red:
                self.set_leds(255, 0, 0)
            self._request(SET_CONTROL_TIMEOUT, struct.pack(">H", cfg.control_timeout_ms))
            self._request(RESET_YAW)
            self._request(RESET_LOCATOR)
            self._request(CLEAR_STREAMING)
            for service in STREAMED:
                self._request(CONFIGURE_STREAMING, service.configuration())
            self._request(START_STREAMING, struct.pack(">H", cfg.stream_period_ms))
        except (serial.SerialException, OSError) as exc:
            self.close()
            raise RvrError(f"RVR link failed on {cfg.port}: {exc}") from exc
        except RvrError:
            self.close()
            raise
        log.info("RVR %s awake, streaming odometry every %d ms", cfg.port, cfg.stream_period_ms)

    def odometry(self) -> Iterator[Odometry]:
        ser = self._serial
        if ser is None:
            raise RvrError("RVR is not open")
        last_sample = self._clock()  # liveness is streamed odometry: a sleeping RVR still answers commands
        while not self._closing.is_set():
            chunk = read_chunk(ser, self._closing, RvrError, "RVR", self.config.port)
            if chunk is None:
                return
            now = self._clock()
            for packet in self._parser.feed(chunk) if chunk else []:
                odom = self._handle(packet, now)
                if odom is not None:
                    last_sample = now
                    yield odom
            if now - last_sample > self.config.stall_timeout_s:
                raise RvrError(f"no odometry from RVR on {self.config.port} for {now - last_sample:.1f} s (asleep?)")

    def drive_tank(self, left: float, right: float) -> None:
        """Wheel velocities normalised to -1..1 (forward positive), under the RVR's speed control."""
        payload = struct.pack(">bb", _normalised_int8(left), _normalised_int8(right))
        self._send(TANK_NORMALIZED, payload)

    def raw_motors(self, left: float, right: float) -> None:
        """Motor duty cycles in -1..1, no speed control."""
        payload = bytes([*_raw_motor(left), *_raw_motor(right)])
        self._send(RAW_MOTORS, payload)

    def stop(self) -> None:
        self.raw_motors(0.0, 0.0)

    def set_leds(self, red: int, green: int, blue: int) -> None:
        colour = bytes([red, green, blue])
        payload = struct.pack(">I", ALL_LEDS_MASK) + colour * ALL_LEDS_COUNT
        self._send(SET_ALL_LEDS, payload)

    def close(self) -> None:
        """Stop streaming and the motors, restore the control timeout; any thread, idempotent."""
        self._closing.set()
        with self._write_lock:
            ser, self._serial = self._serial, None
        if ser is None:
            return
        goodbye = ((STOP_STREAMING, b""), (RAW_MOTORS, bytes(4)), (RESTORE_CONTROL_TIMEOUT, b""))
        send_last_words(ser, b"".join(self._packet(command, payload, Flag(0)).encode() for command, payload in goodbye))
        ser.close()

    def _handle(self, packet: RvrPacket, stamp: float) -> Odometry | None:
        if (packet.device, packet.command) == (STREAMING_DATA.device, STREAMING_DATA.command) and not packet.is_response:
            return self._decoder.add(packet, stamp)
        if packet.is_response and packet.error:
            key = (packet.device, packet.command)
            self._error_replies[key] = self._error_replies.get(key, 0) + 1
            log.warning("RVR refused command %02x/%02x: %s", *key, _error_name(packet.error))
        return None

    def _packet(self, command: CommandId, payload: bytes, reply: Flag) -> RvrPacket:
        self._sequence = (self._sequence + 1) & 0xFF
        flags = int(Flag.IS_ACTIVITY | reply)
        return RvrPacket(command.device, command.command, self._sequence, payload, flags, int(command.target), HOST_ID)

    def _send(self, command: CommandId, payload: bytes = b"") -> None:
        """Fire and forget; the RVR answers only on error (counted by the reader)."""
        reply = Flag.REQUESTS_RESPONSE | Flag.REQUESTS_ERROR_RESPONSE
        with self._write_lock:
            if self._serial is None:
                raise RvrError("RVR is not open")
            try:
                self._serial.write(self._packet(command, payload, reply).encode())
            except (serial.SerialException, OSError) as exc:
                raise RvrError(f"cannot write to RVR on {self.config.port}: {exc}") from exc

    def _request(self, command: CommandId, payload: bytes = b"") -> RvrPacket:
        """Send, wait for the reply, resend on silence (only while nothing else reads the port)."""
        for _ in range(1 + self.config.request_retries):
            with self._write_lock:
                packet = self._packet(command, payload, Flag.REQUESTS_RESPONSE)
                self._serial.write(packet.encode())
            deadline = self._clock() + self.config.reply_timeout_s
            while self._clock() < deadline:
                for reply in self._parser.feed(self._serial.read(self._serial.in_waiting or 1)):
                    if reply.is_response and (reply.device, reply.command, reply.sequence) == (
                        packet.device, packet.command, packet.sequence,
                    ):
                        if reply.error:
                            raise RvrError(f"RVR refused {_command_name(command)}: {_error_name(reply.error)}")
                        return reply
        raise RvrError(
            f"no reply from RVR on {self.config.port} to {_command_name(command)} "
            "(powered on? UART enabled? baud rate?)"
        )


def _command_name(command: CommandId) -> str:
    return f"command {command.device:02x}/{command.command:02x}"


def _error_name(code: int) -> str:
    try:
        return ErrorCode(code).name.lower()
    except ValueError:
        return f"error {code:#04x}"


def _normalised_int8(value: float) -> int:
    return round(max(-1.0, min(1.0, value)) * 127)


def _raw_motor(value: float) -> tuple[int, int]:
    value = max(-1.0, min(1.0, value))
    mode = RawMotorMode.OFF if value == 0 else RawMotorMode.FORWARD if value > 0 else RawMotorMode.REVERSE
    return int(mode), round(abs(value) * 255)
