"""A fake Sphero RVR: differential-drive kinematics behind the real packet protocol, streaming odometry."""

from __future__ import annotations

import math
import struct
import time

from pydantic import BaseModel

from common.types import Pose2
from hardware import rvr
from hardware.fakes.link import FakeSerialDevice, FaultConfig


class FakeRvrConfig(BaseModel):
    max_wheel_speed: float = 1.0  # m/s at full normalised command or full duty
    track_width: float = 0.18
    default_control_timeout_ms: int = 2000


class FakeRvr(FakeSerialDevice):
    """Differential-drive kinematics behind the RVR packet protocol; streams locator and quaternion."""

    def __init__(
        self,
        start_pose: Pose2 = Pose2(0.0, 0.0, 0.0),
        config: FakeRvrConfig | None = None,
        link_path: str | None = None,
        faults: FaultConfig | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(link_path, faults, seed)
        self.config = config or FakeRvrConfig()
        self._pose = start_pose
        self._path_length = 0.0
        self._last_tick = time.monotonic()
        self.commands: list[rvr.RvrPacket] = []
        self._reset()

    @property
    def pose(self) -> Pose2:
        """True world pose."""
        with self._lock:
            return self._pose

    @property
    def path_length(self) -> float:
        """Metres the robot's centre has driven, forwards or back; turning on the spot adds nothing."""
        with self._lock:
            return self._path_length

    def sleep(self) -> None:
        """Fall asleep: streaming stops and its configuration is lost until the next wake."""
        with self._lock:
            self._reset()

    def _reset(self) -> None:
        self.awake = False
        self.leds: list[tuple[int, int, int]] | None = None
        self.control_timeout_ms = self.config.default_control_timeout_ms
        self._wheels = (0.0, 0.0)
        self._last_drive = 0.0
        self._origin = self._pose
        self._slots: dict[int, rvr.StreamingService] = {}
        self._period: float | None = None
        self._next_stream = 0.0
        self._parser = rvr.RvrPacketParser()

    def _on_bytes(self, data: bytes) -> None:
        for packet in self._parser.feed(data):
            self.commands.append(packet)
            error = self._execute(packet)
            wants = packet.flags & rvr.Flag.REQUESTS_RESPONSE
            only_errors = packet.flags & rvr.Flag.REQUESTS_ERROR_RESPONSE
            if wants and (error or not only_errors):
                reply = rvr.RvrPacket(
                    packet.device, packet.command, packet.sequence, b"", int(rvr.Flag.IS_ACTIVITY),
                    packet.source, packet.target, error,
                )
                self._emit(self._encode(reply))

    def _execute(self, p: rvr.RvrPacket) -> int:
        key = (p.device, p.command)
        E = rvr.ErrorCode
        if key == _key(rvr.WAKE):
            self.awake = True
            return E.SUCCESS
        if not self.awake:
            return E.TARGET_UNAVAILABLE
        if key == _key(rvr.RAW_MOTORS) and len(p.payload) == 4:
            lm, ld, rm, rd = p.payload
            self._drive(_raw_speed(lm, ld), _raw_speed(rm, rd))
        elif key == _key(rvr.TANK_NORMALIZED) and len(p.payload) == 2:
            left, right = struct.unpack(">bb", p.payload)
            self._drive(left / 127.0, right / 127.0)
        elif key == _key(rvr.SET_CONTROL_TIMEOUT) and len(p.payload) == 2:
            (self.control_timeout_ms,) = struct.unpack(">H", p.payload)
        elif key == _key(rvr.RESTORE_CONTROL_TIMEOUT):
            self.control_timeout_ms = self.config.default_control_timeout_ms
        elif key == _key(rvr.RESET_YAW):
            self._origin = Pose2(self._origin.x, self._origin.y, self._pose.theta)
        elif key == _key(rvr.RESET_LOCATOR):
            self._origin = Pose2(self._pose.x, self._pose.y, self._origin.theta)
        elif key == _key(rvr.SET_ALL_LEDS) and len(p.payload) == 4 + 3 * rvr.ALL_LEDS_COUNT:
            rgb = p.payload[4:]
            self.leds = [tuple(rgb[i : i + 3]) for i in range(0, len(rgb), 3)]
        elif key == _key(rvr.CLEAR_STREAMING):
            self._slots, self._period = {}, None
        elif key == _key(rvr.CONFIGURE_STREAMING):
            return self._configure(p.payload)
        elif key == _key(rvr.START_STREAMING) and len(p.payload) == 2:
            self._period = struct.unpack(">H", p.payload)[0] / 1000.0
            self._next_stream = time.monotonic()
        elif key == _key(rvr.STOP_STREAMING):
            self._period = None
        else:
            return E.BAD_CID if key[0] in set(rvr.Device) else E.BAD_DID
        return E.SUCCESS

    def _configure(self, payload: bytes) -> int:
        known = {s.service_id: s for s in rvr.STREAMED}
        if len(payload) != 4 or payload[3] != rvr.StreamingService.SIZE_32_BIT:
            return rvr.ErrorCode.BAD_DATA_LENGTH  # one 32-bit service per slot is all we fake
        token, service_id = payload[0], struct.unpack(">H", payload[1:3])[0]
        if service_id not in known:
            return rvr.ErrorCode.BAD_DATA_VALUE
        self._slots[token] = known[service_id]
        return rvr.ErrorCode.SUCCESS

    def _drive(self, left: float, right: float) -> None:
        v = self.config.max_wheel_speed
        self._wheels = (left * v, right * v)
        self._last_drive = time.monotonic()

    def _tick(self, now: float) -> None:
        dt, self._last_tick = now - self._last_tick, now
        if now - self._last_drive > self.control_timeout_ms / 1000.0:
            self._wheels = (0.0, 0.0)
        left, right = self._wheels
        v, w = (left + right) / 2.0, (right - left) / self.config.track_width
        mid = self._pose.theta + w * dt / 2.0
        self._path_length += abs(v) * dt
        self._pose = Pose2(
            self._pose.x + v * math.cos(mid) * dt, self._pose.y + v * math.sin(mid) * dt,
            math.remainder(self._pose.theta + w * dt, 2 * math.pi),
        )
        if self._period is not None and self._slots and now >= self._next_stream:
            self._next_stream += self._period
            self._stream()

    def _stream(self) -> None:
        odom = self._origin.between(self._pose)
        values = {
            rvr.QUATERNION: (math.cos(odom.theta / 2), 0.0, 0.0, math.sin(odom.theta / 2)),
            rvr.LOCATOR: (-odom.y, odom.x),  # RVR locator: X right, Y forward
        }
        for token, service in sorted(self._slots.items()):
            payload = bytes([token]) + service.encode(values[service])
            sd = rvr.STREAMING_DATA
            note = rvr.RvrPacket(sd.device, sd.command, 0xFF, payload, int(rvr.Flag.IS_ACTIVITY), None, int(sd.target))
            self._emit(self._encode(note))

    def _encode(self, packet: rvr.RvrPacket) -> bytes:
        frame = packet.encode()
        if not self._corrupt_next():
            return frame
        body = bytearray(rvr.unescape(frame[1:-1]))
        body[-1] ^= 0x5A
        return bytes([rvr.SOP]) + rvr.escape(bytes(body)) + bytes([rvr.EOP])


def _key(command: rvr.CommandId) -> tuple[int, int]:
    return command.device, command.command


def _raw_speed(mode: int, duty: int) -> float:
    sign = {rvr.RawMotorMode.FORWARD: 1.0, rvr.RawMotorMode.REVERSE: -1.0}.get(mode, 0.0)
    return sign * duty / 255.0
