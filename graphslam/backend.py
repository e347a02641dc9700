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
    robust_kernel: Literal["cauchy", "huber"] = Field("cauchy", description="M-estimator of the loop-closure factors")
    robust_kernel_width: float = Field(3.0, gt=0, description="M-estimator width, in whitened units")
    relinearize_threshold: float = Field(0.01, gt=0, description="iSAM2 relinearises a variable whose update exceeds this")
    relinearize_skip: int = Field(1, ge=1, description="iSAM2 checks for relinearisation every n updates")
    information_floor: float = Field(
        1e-3, gt=0, description="least information of a scan-match or closure factor in any direction: keeps a "
        "corridor's unconstrained axis solvable without claiming anything about it (σ ≈ 30 m)"
    )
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


def odometry_sigmas(config: BackendConfig, motion: Pose2, floors: bool = True) -> np.ndarray:
    """Standard deviations (x, y, theta) of a wheel-odometry increment: per metre travelled and per radian
    turned, plus, with ``floors``, the per-factor floors (a path's accumulated noise leaves them out)."""
    dist = math.hypot(motion.x, motion.y)
    xy, theta = (config.odometry_sigma_xy, config.odometry_sigma_theta) if floors else (0.0, 0.0)
    s_xy = xy + config.odometry_sigma_xy_per_m * dist
    s_th = theta + config.odometry_sigma_theta_per_rad * abs(motion.theta) + config.odometry_sigma_theta_per_m * dist
    return np.array([s_xy, s_xy, s_th])


def to_gtsam(pose: Pose2) -> gtsam.Pose2:
    return gtsam.Pose2(pose.x, pose.y, pose.theta)


def X(k: int) -> int:
    return gtsam.symbol("x", k)


def sanitised(information: np.ndarray, floor: float) -> np.ndarray | None:
    """``information`` made symmetric with every eigenvalue at least ``floor``; None if not finite.

    A scan match along a featureless corridor has (almost) no information along its
    axis; left at zero, a keyframe without odometry would make the system singular.
    """
    info = np.asarray(information, float)
    if info.shape != (3, 3) or not np.all(np.isfinite(info)):
        return None
    values, vectors = np.linalg.eigh(0.5 * (info + info.T))
    return (vectors * np.maximum(values, floor)) @ vectors.T


@dataclass(frozen=True, slots=True, eq=False)
class Chain:
    """The keyframes linked by their odometry and scan matches alone, without any loop closure.

    Row k of ``poses`` (x, y, theta) composes the links from keyframe 0; ``covariance[k]`` is link k's
    (keyframe k relative to k - 1, in k's frame as GTSAM's between factor errs). Loop closures only add
    information, so the chain's uncertainty between two keyframes bounds their relative uncertainty.
    """

    poses: np.ndarray  # n×3
    covariance: np.ndarray  # n×3×3


class SolverError(RuntimeError):
    """iSAM2 refused the graph even after every recovery (should not happen on a valid log)."""


class PoseGraph:
    """Keyframe pose graph. Factors are buffered until :meth:`update` hands them to iSAM2.

    Invariant: every factor in ``_factors`` is in iSAM2, in that order; ``_pending``
    holds those not handed over yet. When iSAM2 refuses a batch (an indeterminate
    system), it is rebuilt from the kept factors without the batch's loop closures,
    then, if need be, with weak priors holding the batch's new poses at their guesses;
    each recovery and dropped factor is counted.
    """

    def __init__(self, config: BackendConfig) -> None:
        self.config = config
        self._params = gtsam.ISAM2Params()
        self._params.setRelinearizeThreshold(config.relinearize_threshold)
        self._params.relinearizeSkip = config.relinearize_skip
        self._isam = gtsam.ISAM2(self._params)
        self._factors: list[tuple[str, object, Constraint | None]] = []  # every kept factor, for rebuilds and the batch pass
        self._pending: list[tuple[str, object, Constraint | None]] = []
        self._new_values = gtsam.Values()
        self._estimate = gtsam.Values()
        self._size = 0
        # per keyframe k: the odometry and scan match from k - 1 as measured (the chain, without closures);
        # ``_chain`` holds their fusion for every k before ``_chain_stale``
        self._links: list[list[Constraint]] = []
        self._chain = Chain(np.zeros((0, 3)), np.zeros((0, 3, 3)))
        self._chain_stale = 0
        self.factor_counts: Counter[str] = Counter()
        self.recoveries = 0
        base = config.robust_kernel_width
        self._robust = (
            gtsam.noiseModel.mEstimator.Cauchy.Create(base)
            if config.robust_kernel == "cauchy"
            else gtsam.noiseModel.mEstimator.Huber.Create(base)
        )

    def __len__(self) -> int:
        return self._size

    @property
    def constraints(self) -> list[Constraint]:
        """Every between-factor of the graph as measured, in the order they were added."""
        return [c for _, _, c in self._factors + self._pending if c is not None]

    def add_pose(self, k: int, guess: Pose2, prior: bool = False) -> None:
        self._new_values.insert(X(k), to_gtsam(guess))
        self._size += 1
        self._links.append([])
        if prior:
            noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(self.config.prior_sigmas, float))
            self._add("prior", gtsam.PriorFactorPose2(X(k), to_gtsam(guess), noise))

    def odometry_noise(self, motion: Pose2) -> gtsam.noiseModel.Base:
        """Motion-proportional diagonal noise for a wheel-odometry increment."""
        return gtsam.noiseModel.Diagonal.Sigmas(odometry_sigmas(self.config, motion))

    def add_odometry(self, i: int, j: int, motion: Pose2, sigmas: np.ndarray | None = None) -> None:
        """A wheel-odometry factor with standard deviations ``sigmas`` (x, y, theta), the noise model's by default."""
        noise = self.odometry_noise(motion) if sigmas is None else gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas, float))
        self._add_between(Constraint("odometry", i, j, motion, np.linalg.inv(noise.covariance())), noise)

    def add_scan_match(self, i: int, j: int, motion: Pose2, information: np.ndarray) -> bool:
        """A scan-match factor; False (and counted) when its information is not finite."""
        info = sanitised(information, self.config.information_floor)
        if info is None:
            self.factor_counts["refused_scan_match"] += 1
            return False
        self._add_between(Constraint("scan_match", i, j, motion, info), gtsam.noiseModel.Gaussian.Information(info))
        return True

    def add_loop_closure(self, i: int, j: int, motion: Pose2, information: np.ndarray) -> bool:
        """A loop closure, always behind the robust kernel; False (and counted) when its information is not finite."""
        info = sanitised(information, self.config.information_floor)
        if info is None:
            self.factor_counts["refused_loop_closure"] += 1
            return False
        noise = gtsam.noiseModel.Robust.Create(self._robust, gtsam.noiseModel.Gaussian.Information(info))
        self._add_between(Constraint("loop_closure", i, j, motion, info), noise)
        return True

    def _add_between(self, constraint: Constraint, noise: gtsam.noiseModel.Base) -> None:
        c = constraint
        if c.kind != "loop_closure" and c.j == c.i + 1:
            self._links[c.j].append(c)
            self._chain_stale = min(self._chain_stale, c.j)
        self._add(c.kind, gtsam.BetweenFactorPose2(X(c.i), X(c.j), to_gtsam(c.motion), noise), c)

    def _add(self, kind: str, factor, constraint: Constraint | None = None) -> None:
        self._pending.append((kind, factor, constraint))
        self.factor_counts[kind] += 1

    def update(self, iterations: int = 1) -> None:
        """Hand only the new factors and values to iSAM2 (plus ``iterations - 1`` extra passes)."""
        if not self._pending and self._new_values.size() == 0:
            return
        try:
            self._isam.update(_graph(self._pending), self._new_values)
            for _ in range(iterations - 1):
                self._isam.update()
            self._factors += self._pending
        except RuntimeError:  # GTSAM's IndeterminantLinearSystemException
            self._recover()
        self._pending = []
        self._new_values = gtsam.Values()
        self._estimate = self._isam.calculateEstimate()

    def _recover(self) -> None:
        self.recoveries += 1
        values = gtsam.Values(self._estimate)
        values.insert(self._new_values)
        kept = [f for f in self._pending if f[0] != "loop_closure"]
        weak = gtsam.noiseModel.Diagonal.Sigmas(np.array([1.0, 1.0, 1.0]))
        holds = [("hold", gtsam.PriorFactorPose2(key, self._new_values.atPose2(key), weak), None) for key in self._new_values.keys()]
        for batch in (kept, kept + holds):
            isam = gtsam.ISAM2(self._params)
            try:
                isam.update(_graph(self._factors + batch), values)
            except RuntimeError:
                continue
            kept_ids = {id(f) for f in batch}
            for kind, _, _ in (f for f in self._pending if id(f) not in kept_ids):
                self.factor_counts[kind] -= 1
                self.factor_counts[f"dropped_{kind}"] += 1
            self._isam, self._factors = isam, self._factors + batch
            return
        raise SolverError(f"iSAM2 refused the graph at {self._size} keyframes even without the new factors")

    def optimise_batch(self) -> None:
        """Levenberg-Marquardt over the whole graph from the iSAM2 estimate."""
        self.update()
        if not self._factors:
            return
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(100)
        self._estimate = gtsam.LevenbergMarquardtOptimizer(_graph(self._factors), self._estimate, params).optimize()

    def pose_array(self) -> np.ndarray:
        """Every keyframe's current estimate as rows ``x, y, theta``, in keyframe order."""
        self.update()
        return gtsam.utilities.extractPose2(self._estimate)

    def marginal_covariance(self, k: int) -> np.ndarray:
        """Keyframe ``k``'s 3×3 marginal covariance (body frame: x, y, theta), from iSAM2."""
        self.update()
        return np.asarray(self._isam.marginalCovariance(X(k)))

    def chain(self) -> Chain:
        """The chain of odometry and scan matches alone (see :class:`Chain`); keyframe 0 has no link and gets
        an unbounded covariance."""
        n, start = len(self._links), self._chain_stale
        if start < n:
            last = gtsam.Pose2(*self._chain.poses[start - 1]) if start else gtsam.Pose2()
            poses, covariance = [], []
            for links in self._links[start:]:
                motion, cov = _fused(links) if links else (gtsam.Pose2(), 1e12 * np.eye(3))
                last = last.compose(motion)
                poses.append((last.x(), last.y(), last.theta()))
                covariance.append(cov)
            self._chain = Chain(
                np.concatenate((self._chain.poses[:start], poses)),
                np.concatenate((self._chain.covariance[:start], covariance)),
            )
            self._chain_stale = n
        return self._chain

    def poses(self) -> list[Pose2]:
        return [Pose2(*row) for row in self.pose_array().tolist()]

    def factor_graph(self) -> gtsam.NonlinearFactorGraph:
        """Every factor as iSAM2 has it (loop closures behind their kernel), to evaluate or optimise other poses."""
        self.update()
        return _graph(self._factors)


def _fused(links: list[Constraint]) -> tuple[gtsam.Pose2, np.ndarray]:
    """The parallel between-factors of one link combined: their information-weighted mean motion (one
    Gauss-Newton step about the first) and its covariance."""
    base = to_gtsam(links[0].motion)
    information = sum(c.information for c in links)
    pull = sum(c.information @ gtsam.Pose2.Logmap(base.between(to_gtsam(c.motion))) for c in links)
    covariance = np.linalg.inv(information)
    return base.compose(gtsam.Pose2.Expmap(covariance @ pull)), covariance


def _graph(factors) -> gtsam.NonlinearFactorGraph:
    graph = gtsam.NonlinearFactorGraph()
    for _, factor, _ in factors:
        graph.add(factor)
    return graph
