"""The online graph-SLAM engine: scans and odometry in, optimised poses out.

Per scan: predict from wheel odometry (or a constant-velocity guess when there is
none), register against a local map of recent keyframes with KISS-ICP, and, on a
keyframe, add odometry and scan-matching factors, look for loop closures and update
iSAM2 with only the new factors. The engine knows nothing about files or maps.

Invariants: keyframe ``k`` is GTSAM variable ``x_k``; every scan's pose is stored as
(keyframe index, motion from that keyframe), so it follows the keyframe when the
graph is re-optimised; the local map always holds the last keyframes at their
current estimates.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.types import Odometry, Pose2, Scan
from graphslam.backend import BackendConfig, Constraint, PoseGraph
from graphslam.loop_closure import LoopCloser, LoopClosureConfig
from graphslam.odometry import OdometryBuffer
from graphslam.registration import PointMap, Registrar, RegistrationConfig


class FrontendConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    max_range: float = Field(30.0, gt=0, description="returns beyond this are not used for registration [m]")
    keyframe_distance: float = Field(0.25, gt=0, description="new keyframe after this much translation [m]")
    keyframe_rotation: float = Field(0.25, gt=0, description="new keyframe after this much rotation [rad]")
    local_map_travel: float = Field(12.0, gt=0, description="local map = keyframes of the last this-many metres of path")
    local_map_rebuild_every: int = Field(10, ge=1, description="rebuild the local map from current estimates every n keyframes")
    max_correction: float = Field(0.5, gt=0, description="registration moving the odometry guess further is refused [m]")
    max_rotation_correction: float = Field(0.35, gt=0, description="same for rotation [rad]")
    registration: RegistrationConfig = Field(default_factory=RegistrationConfig)


class SlamConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    frontend: FrontendConfig = Field(default_factory=FrontendConfig)
    backend: BackendConfig = Field(default_factory=BackendConfig)
    loop_closure: LoopClosureConfig = Field(default_factory=LoopClosureConfig)


@dataclass(frozen=True, eq=False)
class Keyframe:
    index: int
    stamp: float
    scan: Scan
    points: np.ndarray  # N×2 registration points in the robot frame
    odometry: Pose2 | None  # wheel-odometry pose at the stamp, if any


class GraphSlam:
    def __init__(self, config: SlamConfig | None = None, initial_pose: Pose2 = Pose2(0.0, 0.0, 0.0)) -> None:
        self.config = config or SlamConfig()
        fc = self.config.frontend
        self.initial_pose = initial_pose
        self._registrar = Registrar(fc.registration)
        self._local_map = PointMap(fc.registration, radius=max(fc.max_range, fc.local_map_travel) * 2)
        self._graph = PoseGraph(self.config.backend)
        self._loops = LoopCloser(self.config.loop_closure, submap_radius=fc.max_range * 2)
        self._odometry = OdometryBuffer()
        self.keyframes: list[Keyframe] = []
        self._kf = np.zeros((0, 3))  # keyframe estimates (x, y, theta), refreshed after each update
        self._travel: list[float] = []  # path length at each keyframe
        self._scans: list[tuple[float, int, Pose2]] = []  # (stamp, keyframe, motion from it)
        self._last_pose: Pose2 | None = None
        self._velocity = Pose2(0.0, 0.0, 0.0)  # last scan-to-scan motion, for the no-odometry guess
        self._last_stamp = -math.inf
        self._since_rebuild = 0
        self.counts: Counter[str] = Counter()
        self.loop_closures: list[tuple[int, int]] = []

    # --- input --------------------------------------------------------------
    def add_odometry(self, odom: Odometry) -> None:
        self._odometry.add(odom)

    def add_scan(self, scan: Scan) -> Pose2 | None:
        """Process one scan; returns the pose estimate at its stamp, or None if the scan was dropped."""
        if not math.isfinite(scan.stamp) or scan.stamp < self._last_stamp:
            self.counts["scans_out_of_order"] += 1
            return None
        self._last_stamp = scan.stamp
        self.counts["scans"] += 1
        fc = self.config.frontend
        points = self._registrar.prepare(scan.points(fc.max_range))
        odom = self._odometry.pose_at(scan.stamp)
        if not self.keyframes:
            self._add_keyframe(scan, points, odom, self.initial_pose, None, None)
            return self.pose

        last = self.keyframes[-1]
        anchor = self._kf_pose(-1)
        if odom is not None and last.odometry is not None:
            guess = anchor.compose(last.odometry.between(odom))
        else:
            guess = self._last_pose.compose(self._velocity)
        alignment = self._registrar.align(points, self._local_map, guess)
        correction = guess.between(alignment.pose)
        accepted = alignment.ok and (
            odom is None
            or (math.hypot(correction.x, correction.y) <= fc.max_correction and abs(correction.theta) <= fc.max_rotation_correction)
        )
        if not accepted:
            self.counts["registration_fallbacks"] += 1
        pose = alignment.pose if accepted else guess
        motion = anchor.between(pose)
        self._velocity = self._last_pose.between(pose)
        if math.hypot(motion.x, motion.y) >= fc.keyframe_distance or abs(motion.theta) >= fc.keyframe_rotation:
            self._add_keyframe(scan, points, odom, pose, motion, alignment.information if accepted else None)
        else:
            self._scans.append((scan.stamp, len(self.keyframes) - 1, motion))
            self._last_pose = pose
        return self.pose

    # --- keyframes ----------------------------------------------------------
    def _add_keyframe(self, scan, points, odom, pose, motion, information) -> None:
        k = len(self.keyframes)
        kf = Keyframe(k, scan.stamp, scan, points, odom)
        graph = self._graph
        graph.add_pose(k, pose, prior=(k == 0))
        if k > 0:
            prev = self.keyframes[-1]
            if odom is not None and prev.odometry is not None:
                graph.add_odometry(k - 1, k, prev.odometry.between(odom))
            if information is not None:
                graph.add_scan_match(k - 1, k, motion, information)
            elif odom is None or prev.odometry is None:
                # neither odometry nor a match: keep the graph connected with a weak guess
                graph.add_odometry(k - 1, k, motion)
                self.counts["unconstrained_keyframes"] += 1
        self.keyframes.append(kf)
        self._kf = np.vstack((self._kf, (pose.x, pose.y, pose.theta)))
        step = 0.0 if motion is None else math.hypot(motion.x, motion.y)
        self._travel.append((self._travel[-1] if self._travel else 0.0) + step)

        closed = self._close_loops(k, points)
        graph.update(self.config.backend.loop_closure_iterations if closed else 1)
        self._kf = graph.pose_array()
        self._scans.append((scan.stamp, k, Pose2(0.0, 0.0, 0.0)))
        self._last_pose = self._kf_pose(-1)
        self._update_local_map(points, rebuild=closed)

    def _close_loops(self, k: int, points: np.ndarray) -> bool:
        lc = self.config.loop_closure
        if not lc.enabled or k % lc.check_every:
            return False
        kf_points = [kf.points for kf in self.keyframes]
        closures = self._loops.close(k, points, np.asarray(self._travel), kf_points, self._kf)
        for c in closures:
            self._graph.add_loop_closure(
                c.candidate, c.keyframe, self._kf_pose(c.candidate).between(c.alignment.pose), c.alignment.information, robust=not c.confirmed
            )
            self.loop_closures.append((c.candidate, c.keyframe))
        return bool(closures)

    def _update_local_map(self, points: np.ndarray, rebuild: bool) -> None:
        self._since_rebuild += 1
        if rebuild or self._since_rebuild >= self.config.frontend.local_map_rebuild_every:
            self._since_rebuild = 0
            self._local_map.clear()
            travel = self._travel
            start = len(travel) - 1
            while start > 0 and travel[-1] - travel[start - 1] <= self.config.frontend.local_map_travel:
                start -= 1
            for kf in self.keyframes[start:]:
                self._local_map.add(self._kf_pose(kf.index).transform_points(kf.points))
        else:
            self._local_map.add(self._kf_pose(-1).transform_points(points))

    # --- output -------------------------------------------------------------
    def _kf_pose(self, k: int) -> Pose2:
        x, y, theta = self._kf[k]
        return Pose2(float(x), float(y), float(theta))

    @property
    def pose(self) -> Pose2:
        if not self._scans:
            return self.initial_pose
        _, k, motion = self._scans[-1]
        return self._kf_pose(k).compose(motion)

    def keyframe_poses(self) -> list[Pose2]:
        return [Pose2(*row) for row in self._kf.tolist()]

    def trajectory(self) -> list[tuple[float, Pose2]]:
        """Every scan's pose, from the current keyframe estimates."""
        poses = self.keyframe_poses()
        return [(stamp, poses[k].compose(m)) for stamp, k, m in self._scans]

    def finish(self) -> None:
        """Offline end of run: final batch optimisation if configured."""
        if self.config.backend.final_batch and self.keyframes:
            self._graph.optimise_batch()
            self._kf = self._graph.pose_array()

    @property
    def constraints(self) -> list[Constraint]:
        """Every between-factor of the graph as measured, in the order they were added."""
        return self._graph.constraints

    @property
    def factor_counts(self) -> dict[str, int]:
        return dict(self._graph.factor_counts)

    def summary(self) -> dict:
        return {
            "scans": self.counts["scans"],
            "scans_out_of_order": self.counts["scans_out_of_order"],
            "keyframes": len(self.keyframes),
            "registration_fallbacks": self.counts["registration_fallbacks"],
            "unconstrained_keyframes": self.counts["unconstrained_keyframes"],
            "factors": self.factor_counts,
            "loop_closures": {"accepted": self._loops.accepted, "rejected": self._loops.rejected},
            "odometry_samples_dropped": self._odometry.dropped,
        }
