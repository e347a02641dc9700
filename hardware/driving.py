"""Wheel commands: the random walk on lidar beams, external (teleoperation) commands, twist → tank."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import TextIO

import numpy as np

from common.types import Scan
from hardware.robot_config import BehaviourSection
from node.behaviour import RandomWalk


def tank_from_twist(speed: float, turn_rate: float, track_width: float, full_scale_speed: float) -> tuple[float, float]:
    """Body speed (m/s) and turn rate (rad/s) → normalised (left, right) tank command.

    When a wheel would exceed full scale both are scaled down together, so the
    curvature is kept and only the pace drops.
    """
    half = turn_rate * track_width / 2.0
    left, right = (speed - half) / full_scale_speed, (speed + half) / full_scale_speed
    peak = max(abs(left), abs(right), 1.0)
    return left / peak, right / peak


class LidarRandomWalk:
    """The ballistic random walk of ``node.behaviour`` with the lidar beams as its proximity sensors.

    Pure apart from its random generator: a scan and the time since the last
    command in, a normalised tank command out. Beams without a return count as clear.
    """

    def __init__(self, config: BehaviourSection, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._walk: RandomWalk | None = None
        self._layout: tuple[int, float, float] | None = None

    def wheels(self, scan: Scan, dt: float) -> tuple[float, float]:
        layout = (len(scan.ranges), scan.angle_min, scan.angle_increment)
        if layout != self._layout:  # a lidar reconfigured between sessions; keep any turn in progress
            turn_left = self._walk.turn_left if self._walk is not None else np.zeros(1)
            self._walk = RandomWalk(self.config.walk, 1, scan.angles, self._rng)
            self._walk.turn_left = turn_left
            self._layout = layout
        proximity = np.asarray(scan.ranges, dtype=float)[None, :]
        speed, turn = self._walk.command(proximity, dt)
        return tank_from_twist(float(speed[0]), float(turn[0]), self.config.track_width, self.config.full_scale_speed)


class ExternalCommands:
    """Wheel commands from a text stream (teleoperation): 'LEFT RIGHT' per line, normalised -1..1.

    The newest command holds for ``timeout_s``; after that the robot stops, so a
    dead teleoperator cannot leave it driving. Bad lines are counted and skipped.
    """

    def __init__(self, timeout_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.timeout_s = timeout_s
        self._clock = clock
        self._latest: tuple[float, float, float] | None = None
        self._lock = threading.Lock()
        self.commands = 0
        self.bad_lines = 0

    def feed_line(self, line: str) -> None:
        try:
            left, right = (float(v) for v in line.replace(",", " ").split())
        except ValueError:
            if line.strip():
                self.bad_lines += 1
            return
        if not (math.isfinite(left) and math.isfinite(right)):
            self.bad_lines += 1
            return
        with self._lock:
            self._latest = (max(-1.0, min(1.0, left)), max(-1.0, min(1.0, right)), self._clock())
            self.commands += 1

    def wheels(self) -> tuple[float, float]:
        with self._lock:
            latest = self._latest
        if latest is None or self._clock() - latest[2] > self.timeout_s:
            return 0.0, 0.0
        return latest[0], latest[1]

    def read_forever(self, stream: TextIO) -> None:
        for line in stream:
            self.feed_line(line)
