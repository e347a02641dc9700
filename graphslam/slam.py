"""The online graph-SLAM engine: scans and odometry in, optimised poses out.

Per scan: predict from wheel odometry, its heading drift per metre removed (learnt
from the scan matches, see ``odometry_calibration``), or from a constant-velocity guess
when there is none, and register against a local map of recent keyframes with KISS-ICP
(with ``frontend.register_every_scan`` off, only once the wheels have moved a keyframe's distance
or rotation, as Gmapping's linearUpdate / angularUpdate: the scans between follow the wheels). When
that fails (a fast turn, odometry jittering by tens of degrees) a correlative
search over the correction limits finds the start ICP needs. On a keyframe: add
odometry and scan-matching factors (point-to-line information, calibrated against
ground truth), look for loop closures within a window sized by the pose's iSAM2
marginal (or, when the marginal outgrows any window, at the places that look like
the current one), and update iSAM2 with only the new factors. At the end of an offline
run, every keyframe that closed no loop online looks once more for loops that agree
with the final estimate (a loop missed while the pose had drifted is near once later
loops closed), then a batch optimisation. The engine knows nothing about files or maps.

Invariants: keyframe ``k`` is GTSAM variable ``x_k``; every scan's pose is stored as
(keyframe index, motion from that keyframe), so it follows the keyframe when the
graph is re-optimised; the local map holds the last keyframes at their current
estimates, except those whose registration failed (their poses are odometry's
guesses) until failures persist so long that the map no longer covers the robot.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.types import Odometry, Pose2, Scan
from graphslam.backend import BackendConfig, Constraint, PoseGraph, odometry_sigmas
from graphslam.correlative import correlative_search
from graphslam.loop_closure import LoopCloser, LoopClosure, LoopClosureConfig
from graphslam.odometry import OdometryBuffer
from graphslam.odometry_calibration import HeadingDrift, HeadingNoise, OdometryCalibrationConfig
from graphslam.registration import Alignment, PointMap, Registrar, RegistrationConfig

if TYPE_CHECKING:
    import gtsam


class FrontendConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    max_range: float = Field(30.0, gt=0, description="returns beyond this are not used for registration [m]")
    keyframe_distance: float = Field(0.25, gt=0, description="new keyframe after this much translation [m]")
    keyframe_rotation: float = Field(0.25, gt=0, description="new keyframe after this much rotation [rad]")
    local_map_travel: float = Field(12.0, gt=0, description="local map = keyframes of the last this-many metres of path")
    local_map_rebuild_every: int = Field(10, ge=1, description="rebuild the local map from current estimates every n keyframes")
    max_correction: float = Field(0.5, gt=0, description="registration moving the odometry guess further is refused [m]")
    max_rotation_correction: float = Field(0.35, gt=0, description="same for rotation [rad]")
    rescue_ambiguity: float = Field(
        0.9, gt=0, le=1, description="a correlative rescue of a failed ICP must be at least this unambiguous"
    )
    reseed_after: int = Field(
        3, ge=1, description="keyframes failing registration in a row: the map no longer covers the robot, so the "
        "next one enters the local map at its odometry pose (before that, failed scans stay out)"
    )
    register_every_scan: bool = Field(
        True, description="False: with wheel odometry, a scan is registered only once odometry has moved a keyframe's "
        "distance or rotation from the last keyframe (Gmapping's linearUpdate / angularUpdate); the scans between "
        "get odometry's motion from that keyframe"
    )
    registration: RegistrationConfig = Field(default_factory=RegistrationConfig)

    def keyframe_due(self, motion: Pose2) -> bool:
        """Whether ``motion`` from the last keyframe makes a new one (the rule of every pose source)."""
        return math.hypot(motion.x, motion.y) >= self.keyframe_distance or abs(motion.theta) >= self.keyframe_rotation


class SlamConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    frontend: FrontendConfig = Field(default_factory=FrontendConfig)
    backend: BackendConfig = Field(default_factory=BackendConfig)
    loop_closure: LoopClosureConfig = Field(default_factory=LoopClosureConfig)
    odometry_calibration: OdometryCalibrationConfig = Field(default_factory=OdometryCalibrationConfig)


@dataclass(frozen=True, eq=False)
class Keyframe:
    index: int
    stamp: float
    scan: Scan
    points: np.ndarray  # N×2 registration points in the robot frame
    odometry: Pose2 | None  # wheel-odometry pose at the stamp, its heading drift removed, if any
    raw_odometry: Pose2 | None  # the same as logged
    in_local_map: bool = True  # False: its registration failed, its pose is odometry's guess


class GraphSlam:
    def __init__(self, config: SlamConfig | None = None, initial_pose: Pose2 = Pose2(0.0, 0.0, 0.0)) -> None:
        self.config = config or SlamConfig()
        fc = self.config.frontend
        self.initial_pose = initial_pose
        self._registrar = Registrar(fc.registration)
        self._local_map = PointMap(fc.registration, radius=max(fc.max_range, fc.local_map_travel) * 2)
        self._graph = PoseGraph(self.config.backend)
        self._loops = LoopCloser(self.config.loop_closure)
        self._raw_odometry = OdometryBuffer()  # as logged
        self._odometry = OdometryBuffer()  # the same samples, the heading drift removed as estimated at the time
        self._drift = HeadingDrift(self.config.odometry_calibration)
        self._heading_noise = HeadingNoise(self.config.odometry_calibration)
        self.keyframes: list[Keyframe] = []
        self._kf = np.zeros((0, 3))  # keyframe estimates (x, y, theta), refreshed after each update
        self._travel: list[float] = []  # path length at each keyframe
        self._scans: list[tuple[float, int, Pose2]] = []  # (stamp, keyframe, motion from it)
        self._last_pose: Pose2 | None = None
        self._velocity = Pose2(0.0, 0.0, 0.0)  # last scan-to-scan motion, for the no-odometry guess
        self._last_stamp = -math.inf
        self._since_rebuild = 0
        self._failures = 0  # keyframes in a row whose registration failed
        self.counts: Counter[str] = Counter()
        self.loop_closures: list[tuple[int, int]] = []
        self._covariance: tuple[int, np.ndarray] | None = None  # (keyframe, its marginal), computed on demand

    # --- input --------------------------------------------------------------
    def add_odometry(self, odom: Odometry) -> None:
        if self._raw_odometry.add(odom):
            self._odometry.add(Odometry(odom.stamp, self._drift.apply(odom.pose)))

    def add_scan(self, scan: Scan) -> Pose2 | None:
        """Process one scan; returns the pose estimate at its stamp, or None if the scan was dropped."""
        if not math.isfinite(scan.stamp) or scan.stamp < self._last_stamp:
            self.counts["scans_out_of_order"] += 1
            return None
        self._last_stamp = scan.stamp
        self.counts["scans"] += 1
        fc = self.config.frontend
        odom = self._odometry.pose_at(scan.stamp)
        if not self.keyframes:
            self._add_keyframe(scan, self._registrar.prepare(scan.points(fc.max_range)), odom, self.initial_pose, None, None)
            return self.pose

        last = self.keyframes[-1]
        anchor = self.keyframe_pose(-1)
        wheels = odom is not None and last.odometry is not None
        guess = anchor.compose(last.odometry.between(odom)) if wheels else self._last_pose.compose(self._velocity)
        if wheels and not fc.register_every_scan and not fc.keyframe_due(anchor.between(guess)):
            self.counts["scans_not_registered"] += 1
            points, alignment, pose = None, None, guess
        else:
            points = self._registrar.prepare(scan.points(fc.max_range))
            alignment = self._register(points, guess, odom is not None)
            if alignment is None:
                self.counts["registration_fallbacks"] += 1
            pose = guess if alignment is None else alignment.pose
        motion = anchor.between(pose)
        self._velocity = self._last_pose.between(pose)
        if fc.keyframe_due(motion):  # never for a scan not registered
            self._add_keyframe(scan, points, odom, pose, motion, None if alignment is None else alignment.information)
        else:
            self._scans.append((scan.stamp, len(self.keyframes) - 1, motion))
            self._last_pose = pose
        return self.pose

    def _register(self, points: np.ndarray, guess: Pose2, bounded: bool) -> Alignment | None:
        """Scan-to-map ICP from ``guess``; when that fails (a fast turn, a jittering odometry) a
        correlative search over the correction limits and ICP from its best pose. None when both fail.

        ``bounded``: the guess is odometry's, and a result moving it by more than the
        correction limits is a wrong match, not a correction.
        """
        fc = self.config.frontend

        def plausible(alignment: Alignment) -> bool:
            correction = guess.between(alignment.pose)
            return alignment.ok and (
                not bounded
                or (math.hypot(correction.x, correction.y) <= fc.max_correction and abs(correction.theta) <= fc.max_rotation_correction)
            )

        first = self._registrar.align(points, self._local_map, guess)
        if plausible(first):
            return first
        self.counts["registration_rescues_tried"] += 1
        match = correlative_search(
            points, self._local_map.points(), guess, fc.max_correction, fc.max_rotation_correction,
            resolution=0.05, heading_step=math.radians(1.0), sigma=0.05, exclusion=(0.3, math.radians(5.0)),
        )
        if match is None or match.ambiguity > fc.rescue_ambiguity:
            return None
        rescued = self._registrar.align(points, self._local_map, match.pose)
        if not plausible(rescued):
            return None
        self.counts["registration_rescues"] += 1
        return rescued

    # --- keyframes ----------------------------------------------------------
    def _add_keyframe(self, scan, points, odom, pose, motion, information) -> None:
        k = len(self.keyframes)
        self._failures = 0 if information is not None else self._failures + 1
        # a keyframe whose registration failed stays out of the local map, unless failures persist
        # (then the map no longer covers the robot and must grow from the odometry pose)
        in_map = information is not None or k == 0 or self._failures >= self.config.frontend.reseed_after
        raw = self._raw_odometry.pose_at(scan.stamp)
        kf = Keyframe(k, scan.stamp, scan, points, odom, raw, in_local_map=in_map)
        graph = self._graph
        graph.add_pose(k, pose, prior=(k == 0))
        if k > 0:
            prev = self.keyframes[-1]
            wheels = odom is not None and prev.odometry is not None
            if wheels:
                corrected = prev.odometry.between(odom)
                model = odometry_sigmas(self.config.backend, corrected)
                graph.add_odometry(k - 1, k, corrected, self._heading_noise.sigmas(model))
            matched = information is not None and graph.add_scan_match(k - 1, k, motion, information)
            if matched and wheels:  # the match measures the heading the wheels missed, and how far they err
                increment = prev.raw_odometry.between(raw)
                wheel_sigma = odometry_sigmas(self.config.backend, increment)[2]
                match_sigma = math.sqrt(max(float(np.linalg.pinv(information)[2, 2]), 0.0))
                self._drift.observe(increment, motion, math.hypot(wheel_sigma, match_sigma))
                self._heading_noise.observe(corrected, motion, float(model[2]))
            if not matched and not wheels:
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
        self._last_pose = self.keyframe_pose(-1)
        self._update_local_map(kf, rebuild=closed)

    def _close_loops(self, k: int, points: np.ndarray) -> bool:
        lc = self.config.loop_closure
        if not lc.enabled or k % lc.check_every:
            return False
        kf_points = [kf.points for kf in self.keyframes]
        covariance = self._graph.marginal_covariance(k)
        closures = self._loops.close(
            k, points, np.asarray(self._travel), kf_points, self._kf, covariance, self._graph.marginal_covariance,
            self._graph.chain(),
        )
        self._add_loop_closures(closures)
        return bool(closures)

    def _add_loop_closures(self, closures: list[LoopClosure]) -> None:
        for c in closures:
            self._graph.add_loop_closure(
                c.candidate, c.keyframe, self.keyframe_pose(c.candidate).between(c.alignment.pose), c.alignment.information
            )
            self.loop_closures.append((c.candidate, c.keyframe))

    def _close_loops_again(self, progress: Callable[[int, int], None] | None) -> None:
        """Every keyframe's loop closures looked for once more, in path order, from the estimate as it
        stands after the whole log: the online pass looks only from the estimate of its time, and a loop
        it missed because the pose had drifted too far is near once later loops have closed. Keyframes
        that closed a loop online are left alone, and only plain closures that agree with that estimate
        (within ``final_pass_correction``) are taken (searching again made Acapulco's worst run worse and
        cost several times as much: docs/accuracy.md)."""
        lc = self.config.loop_closure
        closer = LoopCloser(lc.model_copy(update={"small_correction": lc.final_pass_correction}), search=False)
        kf_points = [kf.points for kf in self.keyframes]
        travel = np.asarray(self._travel)
        closed = {j for _, j in self.loop_closures}
        for k in range(0, len(self.keyframes), lc.check_every):
            if progress is not None:
                progress(k, len(self.keyframes))
            if k in closed:
                continue
            found = closer.close(
                k, kf_points[k], travel, kf_points, self._kf, self._graph.marginal_covariance(k),
                self._graph.marginal_covariance, self._graph.chain(),
            )
            if found:
                self._add_loop_closures(found)
                self.counts["final_pass_closures"] += len(found)
                self._graph.update(self.config.backend.loop_closure_iterations)
                self._kf = self._graph.pose_array()

    def _update_local_map(self, keyframe: Keyframe, rebuild: bool) -> None:
        """Keyframes of the last ``local_map_travel`` metres at their current estimates; scans that
        failed registration stay out (their poses are odometry's guesses)."""
        self._since_rebuild += 1
        if rebuild or self._since_rebuild >= self.config.frontend.local_map_rebuild_every:
            self._since_rebuild = 0
            self._local_map.clear()
            travel = self._travel
            start = len(travel) - 1
            while start > 0 and travel[-1] - travel[start - 1] <= self.config.frontend.local_map_travel:
                start -= 1
            batch, seeded = [], False  # one add of the keyframes in order is the same as one add each
            for kf in self.keyframes[start:]:
                if kf.in_local_map or not seeded:
                    batch.append(self.keyframe_pose(kf.index).transform_points(kf.points))
                    seeded = seeded or len(kf.points) > 0
            self._local_map.add(np.vstack(batch))
        elif keyframe.in_local_map or self._local_map.empty():
            self._local_map.add(self.keyframe_pose(-1).transform_points(keyframe.points))

    # --- output -------------------------------------------------------------
    def keyframe_pose(self, k: int) -> Pose2:
        """Keyframe ``k``'s current estimate."""
        x, y, theta = self._kf[k]
        return Pose2(float(x), float(y), float(theta))

    @property
    def pose(self) -> Pose2:
        if not self._scans:
            return self.initial_pose
        _, k, motion = self._scans[-1]
        return self.keyframe_pose(k).compose(motion)

    def keyframe_poses(self) -> list[Pose2]:
        return [Pose2(*row) for row in self._kf.tolist()]

    def keyframe_pose_array(self) -> np.ndarray:
        """The keyframe estimates as N×3 rows of x, y, theta (a copy): ``keyframe_poses`` without a
        ``Pose2`` per keyframe, for callers that look at every keyframe often."""
        return self._kf.copy()

    def pose_covariance(self) -> np.ndarray | None:
        """The newest keyframe's marginal covariance (x, y, theta in its own frame), once per keyframe;
        None before the first keyframe."""
        if not self.keyframes:
            return None
        k = len(self.keyframes) - 1
        if self._covariance is None or self._covariance[0] != k:
            self._covariance = (k, self._graph.marginal_covariance(k))
        return self._covariance[1]

    def trajectory(self) -> list[tuple[float, Pose2]]:
        """Every scan's pose, from the current keyframe estimates."""
        poses = self.keyframe_poses()
        return [(stamp, poses[k].compose(m)) for stamp, k, m in self._scans]

    def finish(self, progress: Callable[[int, int], None] | None = None) -> None:
        """Offline end of run: the loops closed once more along the whole path (``loop_closure.final_pass``),
        then the batch optimisation (``backend.final_batch``). ``progress(keyframe, keyframes)`` is called
        during the first."""
        lc = self.config.loop_closure
        if lc.enabled and lc.final_pass and self.keyframes:
            self._close_loops_again(progress)
        if self.config.backend.final_batch and self.keyframes:
            self._graph.optimise_batch()
            self._kf = self._graph.pose_array()

    @property
    def constraints(self) -> list[Constraint]:
        """Every between-factor of the graph as measured, in the order they were added."""
        return self._graph.constraints

    def factor_graph(self) -> gtsam.NonlinearFactorGraph:
        """Every factor of the pose graph, keyframe k's pose under ``graphslam.backend.X(k)``: to evaluate or
        optimise other poses against the same measurements (``benchmarks/bench_optimum.py``)."""
        return self._graph.factor_graph()

    @property
    def factor_counts(self) -> dict[str, int]:
        return dict(self._graph.factor_counts)

    def summary(self) -> dict:
        return {
            "scans": self.counts["scans"],
            "scans_out_of_order": self.counts["scans_out_of_order"],
            "scans_not_registered": self.counts["scans_not_registered"],
            "keyframes": len(self.keyframes),
            "registration_fallbacks": self.counts["registration_fallbacks"],
            "registration_rescues": self.counts["registration_rescues"],
            "registration_rescues_tried": self.counts["registration_rescues_tried"],
            "unconstrained_keyframes": self.counts["unconstrained_keyframes"],
            "solver_recoveries": self._graph.recoveries,
            "factors": self.factor_counts,
            "loop_closures": {
                "accepted": self._loops.accepted,
                "rejected": self._loops.rejected,
                "ambiguous": self._loops.ambiguous,
                "unconfirmed": self._loops.unconfirmed,
                "recognised": self._loops.recognised,
                "implausible": self._loops.implausible,
                "added_by_final_pass": self.counts["final_pass_closures"],
            },
            "odometry_samples_dropped": self._raw_odometry.dropped,
            "odometry_calibration": {**self._drift.summary(), **self._heading_noise.summary()},
        }
