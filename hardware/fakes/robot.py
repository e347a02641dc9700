"""A fake robot: a fake RVR carrying a fake X4, so what the lidar sees follows the drive commands."""

from __future__ import annotations

from common.types import Pose2
from hardware.fakes.link import FaultConfig
from hardware.fakes.rvr import FakeRvr
from hardware.fakes.world import SegmentWorld
from hardware.fakes.x4 import FakeX4, FakeX4Config


class FakeRobot:
    """A fake RVR carrying a fake X4 (lidar 0 deg at ``mount_yaw`` in the robot frame)."""

    def __init__(
        self,
        start_pose: Pose2 = Pose2(0.0, 0.0, 0.0),
        world: SegmentWorld | None = None,
        mount_yaw: float = 0.0,
        x4_config: FakeX4Config | None = None,
        x4_link: str | None = None,
        rvr_link: str | None = None,
        faults: FaultConfig | None = None,
        seed: int = 0,
    ) -> None:
        mount = Pose2(0.0, 0.0, mount_yaw)
        self.rvr = FakeRvr(start_pose, link_path=rvr_link, faults=faults, seed=seed)
        self.x4 = FakeX4(
            world, lambda: self.rvr.pose.compose(mount), x4_config, link_path=x4_link, faults=faults, seed=seed + 1
        )

    def start(self) -> None:
        self.rvr.start()
        self.x4.start()

    def stop(self) -> None:
        self.x4.stop()
        self.rvr.stop()
