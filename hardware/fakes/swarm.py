"""Several fake robots in one fake world, each with a fake camera that sees the others.

The fake world owns every robot's true pose, so one robot's camera can report
the range and bearing of another. Device ``i`` of ``folder`` is at
``x4-<i>``, ``rvr-<i>`` and ``camera-<i>``. The lidars see the walls only, not
the other robots.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from common.types import Pose2
from hardware.fakes.camera import FakeCamera, FakeCameraConfig
from hardware.fakes.link import FakeSerialDevice, FaultConfig
from hardware.fakes.robot import FakeRobot
from hardware.fakes.world import SegmentWorld
from hardware.fakes.x4 import FakeX4Config


class FakeSwarm:
    def __init__(
        self,
        start_poses: Sequence[Pose2],
        folder: Path,
        world: SegmentWorld | None = None,
        camera: FakeCameraConfig | None = None,
        x4_config: FakeX4Config | None = None,
        faults: FaultConfig | None = None,
        seed: int = 0,
    ) -> None:
        self.world = world or SegmentWorld.room_with_box()
        self.robots = [
            FakeRobot(pose, self.world, 0.0, x4_config, str(folder / f"x4-{i}"), str(folder / f"rvr-{i}"), faults,
                      seed + 10 * i)
            for i, pose in enumerate(start_poses)
        ]
        self.cameras = [
            FakeCamera(self.world, self._true_pose(i), self._others(i), camera, str(folder / f"camera-{i}"), faults,
                       seed + 10 * i + 2)
            for i in range(len(self.robots))
        ]

    def _true_pose(self, i: int):
        return lambda: self.robots[i].rvr.pose

    def _others(self, i: int):
        return lambda: [r.rvr.pose for j, r in enumerate(self.robots) if j != i]

    def devices(self) -> dict[str, FakeSerialDevice]:
        """Every device by its link name (``x4-0``, ``rvr-0``, ``camera-0``, ...)."""
        out: dict[str, FakeSerialDevice] = {}
        for i, (robot, camera) in enumerate(zip(self.robots, self.cameras)):
            out |= {f"x4-{i}": robot.x4, f"rvr-{i}": robot.rvr, f"camera-{i}": camera}
        return out

    def start(self) -> None:
        for device in self.devices().values():
            device.start()

    def stop(self) -> None:
        for device in self.devices().values():
            device.stop()
