"""The GTSAM back end: a Pose2 factor graph over keyframes, optimised online with iSAM2.

Variables are ``gtsam.symbol('x', k)`` for keyframe ``k``. Odometry and scan-matching
constraints are Gaussian between factors; loop closures are wrapped in a robust
M-estimator so that one wrong closure cannot drag the graph away.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Literal

import gtsam
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.types import Pose2


class BackendConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    prior_sigmas: tuple[float, float, float] = Field(
        (1e-3, 1e-3, 1e-3), description="standard deviations of the known initial pose (x, y [m], theta [rad])"
    )
    odometry_sigma_xy: float = Field(0.02, gt=0, description="odometry translation noise floor [m]")
    odometry_sigma_xy_per_m: float = Field(0.1, ge=0, description="odometry translation noise per metre travelled")
    odometry_sigma_theta: float = Field(0.01, gt=0, description="odometry rotation noise floor [rad]")
    odometry_sigma_theta_per_rad: float = Field(0.1, ge=0, description="odometry rotation noise per radian turned")
    odometry_sigma_theta_per_m: float = Field(0.05, ge=0, description="odometry rotation noise per metre travelled")
    robust_kernel: Literal["cauchy", "huber"] = "cauchy"
    robust_kernel_width: float = Field(3.0, gt=0, description="M-estimator width, in whitened units")
    relinearize_threshold: float = Field(0.01, gt=0)
    relinearize_skip: int = Field(1, ge=1)
    loop_closure_iterations: int = Field(3, ge=1, description="extra iSAM2 updates after a loop closure")
    final_batch: bool = Field(True, description="offline runs: finish with a Levenberg-Marquardt batch optimisation")


@dataclass(frozen=True, slots=True, eq=False)
class Constraint:
    """One between-factor as measured: keyframe ``j``'s pose in keyframe ``i``'s frame, with its information."""

    kind: str  # "odometry", "scan_match" or "loop_closure"
    i: int
    j: int
    motion: Pose2
    information: np.ndarray  # 3×3 over GTSAM's Pose2 tangent (x, y, theta)


def to_gtsam(pose: Pose2) -> gtsam.Pose2:
    return gtsam.Pose2(pose.x, pose.y, pose.theta)


def X(k: int) -> int:
    return gtsam.symbol("x", k)


class PoseGraph:
    """Keyframe pose graph. Factors are buffered until :meth:`update` hands them to iSAM2."""

    def __init__(self, config: BackendConfig) -> None:
        self.config = config
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(config.relinearize_threshold)
        params.relinearizeSkip = config.relinearize_skip
        self._isam = gtsam.ISAM2(params)
        self._graph = gtsam.NonlinearFactorGraph()  # every factor, for the batch pass
        self._initial = gtsam.Values()  # every first guess, for the batch pass
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._estimate = gtsam.Values()
        self.factor_counts: Counter[str] = Counter()
        self.constraints: list[Constraint] = []
        base = config.robust_kernel_width
        self._robust = (
            gtsam.noiseModel.mEstimator.Cauchy.Create(base)
            if config.robust_kernel == "cauchy"
            else gtsam.noiseModel.mEstimator.Huber.Create(base)
        )

    def __len__(self) -> int:
        return self._initial.size()

    def add_pose(self, k: int, guess: Pose2, prior: bool = False) -> None:
        self._new_values.insert(X(k), to_gtsam(guess))
        self._initial.insert(X(k), to_gtsam(guess))
        if prior:
            noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(self.config.prior_sigmas, float))
            self._add(gtsam.PriorFactorPose2(X(k), to_gtsam(guess), noise), "prior")

    def odometry_noise(self, motion: Pose2) -> gtsam.noiseModel.Base:
        """Motion-proportional diagonal noise for a wheel-odometry increment."""
        c = self.config
        dist = math.hypot(motion.x, motion.y)
        s_xy = c.odometry_sigma_xy + c.odometry_sigma_xy_per_m * dist
        s_th = c.odometry_sigma_theta + c.odometry_sigma_theta_per_rad * abs(motion.theta) + c.odometry_sigma_theta_per_m * dist
        return gtsam.noiseModel.Diagonal.Sigmas(np.array([s_xy, s_xy, s_th]))

    def add_odometry(self, i: int, j: int, motion: Pose2) -> None:
        noise = self.odometry_noise(motion)
        self._add_between(Constraint("odometry", i, j, motion, np.linalg.inv(noise.covariance())), noise)

    def add_scan_match(self, i: int, j: int, motion: Pose2, information: np.ndarray) -> None:
        self._add_between(Constraint("scan_match", i, j, motion, information), gtsam.noiseModel.Gaussian.Information(information))

    def add_loop_closure(self, i: int, j: int, motion: Pose2, information: np.ndarray, robust: bool = True) -> None:
        """A loop closure; ``robust=False`` only for closures verified beyond one registration."""
        noise = gtsam.noiseModel.Gaussian.Information(information)
        if robust:
            noise = gtsam.noiseModel.Robust.Create(self._robust, noise)
        self._add_between(Constraint("loop_closure", i, j, motion, information), noise)

    def _add_between(self, constraint: Constraint, noise: gtsam.noiseModel.Base) -> None:
        self.constraints.append(constraint)
        c = constraint
        self._add(gtsam.BetweenFactorPose2(X(c.i), X(c.j), to_gtsam(c.motion), noise), c.kind)

    def _add(self, factor, kind: str) -> None:
        self._new_factors.add(factor)
        self._graph.add(factor)
        self.factor_counts[kind] += 1

    def update(self, iterations: int = 1) -> None:
        """Hand only the new factors and values to iSAM2 (plus ``iterations - 1`` extra passes)."""
        if self._new_factors.size() == 0 and self._new_values.size() == 0:
            return
        self._isam.update(self._new_factors, self._new_values)
        for _ in range(iterations - 1):
            self._isam.update()
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._estimate = self._isam.calculateEstimate()

    def optimise_batch(self) -> None:
        """Levenberg-Marquardt over the whole graph from the iSAM2 estimate."""
        self.update()
        if self._graph.size() == 0:
            return
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(100)
        self._estimate = gtsam.LevenbergMarquardtOptimizer(self._graph, self._estimate, params).optimize()

    def pose_array(self) -> np.ndarray:
        """Every keyframe's current estimate as rows ``x, y, theta``, in keyframe order."""
        self.update()
        return gtsam.utilities.extractPose2(self._estimate)

    def poses(self) -> list[Pose2]:
        return [Pose2(*row) for row in self.pose_array().tolist()]
