"""A peer's frame from sightings: one ``gtsam.Pose2`` fitted to point pairs, robust to wrong ones.

Each sighting pairs where the peer was in its own frame (its shared pose,
interpolated to the sighting time) with where the observer saw it in the
observer's frame. The unknown ``T`` maps the first onto the second. One pair
fixes two of the three degrees of freedom; pairs spread over the peer's path
fix the rotation too.

The fit is seeded by a minimal-sample consensus (the rigid transform of every
tried pair of sightings, scored by how many sightings it explains), refined by
Levenberg–Marquardt with a robust (Cauchy or Huber) loss, and the sightings
whose whitened residual fails the chi² gate are excluded before the final
solve and its marginal covariance. Closed-form 2-D Procrustes serves as the
seed and as the fallback when GTSAM cannot solve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import gtsam
import numpy as np

from common.types import Pose2

_KEY = 0
#: Point pairs tried by the consensus seed (deterministic for a given set of sightings).
_SEED_PAIRS = 60
#: Pairs closer than this in the peer's frame say nothing about the rotation (m).
_SEED_BASELINE = 0.05


@dataclass(frozen=True, eq=False)
class Correspondence:
    """One usable sighting: the peer's position in its frame, where it was seen in ours, and the
    2×2 covariance of their difference (our frame)."""

    stamp: float
    peer_xy: np.ndarray
    seen_xy: np.ndarray
    covariance: np.ndarray


@dataclass(frozen=True, eq=False)
class FrameSolution:
    pose: Pose2  # T: the peer's frame in ours
    covariance: np.ndarray  # 3×3 (x, y, theta), x and y in our frame; inf where GTSAM could not solve
    inliers: np.ndarray  # bool per correspondence: passed the chi² gate

    @property
    def sigmas(self) -> tuple[float, float, float]:
        d = np.sqrt(np.maximum(np.diag(self.covariance), 0.0))
        return float(d[0]), float(d[1]), float(d[2])

    def sigma_at(self, peer_xy: np.ndarray) -> float:
        """Largest standard deviation of where a point of the peer's frame lands in ours. Far from
        the peer's origin the heading's lever arm dominates the origin's own uncertainty."""
        if not np.isfinite(self.covariance).all():
            return math.inf
        rq = self.pose.transform_points(np.asarray(peer_xy, float)[None])[0] - (self.pose.x, self.pose.y)
        jacobian = np.array([[1.0, 0.0, -rq[1]], [0.0, 1.0, rq[0]]])
        return float(math.sqrt(max(np.linalg.eigvalsh(jacobian @ self.covariance @ jacobian.T)[-1], 0.0)))


def solve_frame(
    pairs: list[Correspondence], loss: Literal["cauchy", "huber"], loss_k: float, gate: float
) -> FrameSolution | None:
    """The frame fitting ``pairs`` and which of them it explains; None with fewer than two pairs."""
    if len(pairs) < 2:
        return None
    peer = np.array([p.peer_xy for p in pairs])
    seen = np.array([p.seen_xy for p in pairs])
    info = np.linalg.inv(np.array([p.covariance for p in pairs]))
    seed = _consensus_seed(peer, seen, info, gate)
    estimate = _optimise(pairs, seed, loss, loss_k)
    inliers = _chi2(estimate, peer, seen, info) <= gate
    if inliers.sum() < 2:
        return FrameSolution(estimate, np.full((3, 3), np.inf), inliers)
    kept = [p for p, ok in zip(pairs, inliers) if ok]
    final = _optimise(kept, estimate, loss, loss_k)
    return FrameSolution(final, _covariance(kept, final, loss, loss_k), _chi2(final, peer, seen, info) <= gate)


def procrustes(peer: np.ndarray, seen: np.ndarray, weights: np.ndarray | None = None) -> Pose2:
    """The rigid transform mapping ``peer`` points onto ``seen`` points in the weighted least-squares sense."""
    w = np.ones(len(peer)) if weights is None else weights
    w = w / w.sum()
    mp, ms = w @ peer, w @ seen
    a, b = peer - mp, seen - ms
    cross = float(np.sum(w * (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])))
    dot = float(np.sum(w * (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])))
    theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    return Pose2(float(ms[0] - (c * mp[0] - s * mp[1])), float(ms[1] - (s * mp[0] + c * mp[1])), theta)


def _consensus_seed(peer: np.ndarray, seen: np.ndarray, info: np.ndarray, gate: float) -> Pose2:
    """Procrustes on the sightings explained by the best two-sighting hypothesis (or by the fit of all)."""
    n = len(peer)
    rng = np.random.default_rng(n)
    i = rng.integers(0, n, _SEED_PAIRS)
    j = rng.integers(0, n, _SEED_PAIRS)
    ok = np.hypot(*(peer[j] - peer[i]).T) > _SEED_BASELINE
    hypotheses = [procrustes(peer, seen)]
    hypotheses += [procrustes(peer[[a, b]], seen[[a, b]]) for a, b in zip(i[ok], j[ok])]
    chi2 = np.array([_chi2(h, peer, seen, info) for h in hypotheses])
    explained = chi2 <= gate
    best = int(np.lexsort((np.where(explained, chi2, 0.0).sum(axis=1), -explained.sum(axis=1)))[0])
    inliers = explained[best]
    return procrustes(peer[inliers], seen[inliers]) if inliers.sum() >= 2 else hypotheses[best]


def _chi2(pose: Pose2, peer: np.ndarray, seen: np.ndarray, info: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis residual of every pair under ``pose``."""
    r = pose.transform_points(peer) - seen
    return np.einsum("ni,nij,nj->n", r, info, r)


def _graph(pairs: list[Correspondence], loss: str, loss_k: float) -> gtsam.NonlinearFactorGraph:
    estimator = (gtsam.noiseModel.mEstimator.Cauchy if loss == "cauchy" else gtsam.noiseModel.mEstimator.Huber).Create(loss_k)
    graph = gtsam.NonlinearFactorGraph()
    for p in pairs:
        noise = gtsam.noiseModel.Robust.Create(estimator, gtsam.noiseModel.Gaussian.Covariance(p.covariance))
        graph.add(gtsam.CustomFactor(noise, [_KEY], _error_function(p.peer_xy, p.seen_xy)))
    return graph


def _error_function(peer_xy: np.ndarray, seen_xy: np.ndarray):
    """``T.transformFrom(peer_xy) - seen_xy``, with its Jacobian in T's tangent space (vx, vy, omega)."""
    qx, qy = float(peer_xy[0]), float(peer_xy[1])

    def error(factor: gtsam.CustomFactor, values: gtsam.Values, jacobians: list[np.ndarray] | None) -> np.ndarray:
        t = values.atPose2(factor.keys()[0])
        c, s = math.cos(t.theta()), math.sin(t.theta())
        if jacobians is not None:
            jacobians[0] = np.array([[c, -s, -s * qx - c * qy], [s, c, c * qx - s * qy]])
        return np.array([t.x() + c * qx - s * qy - seen_xy[0], t.y() + s * qx + c * qy - seen_xy[1]])

    return error


def _optimise(pairs: list[Correspondence], start: Pose2, loss: str, loss_k: float) -> Pose2:
    initial = gtsam.Values()
    initial.insert(_KEY, gtsam.Pose2(start.x, start.y, start.theta))
    try:
        result = gtsam.LevenbergMarquardtOptimizer(_graph(pairs, loss, loss_k), initial, gtsam.LevenbergMarquardtParams()).optimize()
    except RuntimeError:  # an indeterminate system: keep the closed-form seed
        return start
    t = result.atPose2(_KEY)
    return Pose2(float(t.x()), float(t.y()), float(t.theta()))


def _covariance(pairs: list[Correspondence], pose: Pose2, loss: str, loss_k: float) -> np.ndarray:
    """GTSAM's marginal covariance of T, rotated from T's body axes into ours."""
    values = gtsam.Values()
    values.insert(_KEY, gtsam.Pose2(pose.x, pose.y, pose.theta))
    try:
        body = gtsam.Marginals(_graph(pairs, loss, loss_k), values).marginalCovariance(_KEY)
    except RuntimeError:
        return np.full((3, 3), np.inf)
    rot = np.eye(3)
    rot[:2, :2] = pose.matrix()[:2, :2]
    return rot @ body @ rot.T
