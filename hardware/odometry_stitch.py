"""The RVR's odometry sessions stitched into one continuous frame."""

from __future__ import annotations

from common.types import Odometry, Pose2


class OdometryStitcher:
    """One continuous odometry frame over RVR sessions.

    The RVR resets its locator when it is (re)opened, so every session starts a new
    odometry frame at zero. The robot stands still while its RVR is down (it cannot
    drive), so a session's first sample is taken to be where the previous one ended.
    """

    def __init__(self) -> None:
        self._offset = Pose2(0.0, 0.0, 0.0)
        self._last: Pose2 | None = None
        self._new_session = True

    def new_session(self) -> None:
        self._new_session = True

    def add(self, odom: Odometry) -> Odometry:
        if self._new_session:
            self._new_session = False
            if self._last is not None:
                self._offset = self._last.compose(odom.pose.inverse())
        pose = self._offset.compose(odom.pose)
        self._last = pose
        return Odometry(odom.stamp, pose)
