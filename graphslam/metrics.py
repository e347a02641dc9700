"""Trajectory error of an estimate against a reference.

Two measures, both on planar poses matched by nearest timestamp:

* ATE: the RMSE of position after the least-squares rigid alignment of the
  estimate onto the reference (Umeyama's method without scale, in 2-D), as
  ``evo_ape --align`` computes it.
* Relative motion error (Kümmerle et al., "On measuring the accuracy of SLAM
  algorithms", Autonomous Robots 2009): for each pair of consecutive matched
  reference poses, the motion between them in the estimate is compared with
  the reference motion; reported as the mean (and standard deviation) of the
  translational and rotational parts of the difference. It needs no alignment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.types import Pose2
from graphslam.trajectory import Trajectory

DEFAULT_MAX_DT = 0.02
"""Largest stamp difference (s) for two poses to be matched, as in the TUM benchmark tools."""


class MetricsError(ValueError):
    """Trajectories that cannot be compared (too few poses matched in time)."""


@dataclass(frozen=True, slots=True)
class AbsoluteTrajectoryError:
    rmse: float
    mean: float
    median: float
    max: float
    pairs: int
    alignment: Pose2
    """The rigid transform that maps the estimate onto the reference."""


@dataclass(frozen=True, slots=True)
class RelativeMotionError:
    translation_mean: float
    translation_std: float
    rotation_mean: float
    """Radians."""
    rotation_std: float
    pairs: int
    """Number of relative motions compared (matched poses minus one)."""


def associate(
    reference_stamps: np.ndarray, estimate_stamps: np.ndarray, max_dt: float = DEFAULT_MAX_DT
) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one match of each reference stamp with its nearest estimate stamp within ``max_dt``.

    Returns index arrays ``(ref_idx, est_idx)`` ordered by reference time. When
    several reference stamps pick the same estimate stamp, the closest keeps it.
    """
    ref = np.asarray(reference_stamps, dtype=float)
    est = np.asarray(estimate_stamps, dtype=float)
    if len(ref) == 0 or len(est) == 0:
        return np.empty(0, dtype=int), np.empty(0, dtype=int)
    est_order = np.argsort(est, kind="stable")
    est_sorted = est[est_order]
    right = np.minimum(np.searchsorted(est_sorted, ref), len(est_sorted) - 1)
    left = np.maximum(right - 1, 0)
    take_left = np.abs(ref - est_sorted[left]) <= np.abs(ref - est_sorted[right])
    nearest = np.where(take_left, left, right)
    dt = np.abs(ref - est_sorted[nearest])
    ref_idx = np.flatnonzero(dt <= max_dt)
    est_idx = est_order[nearest[ref_idx]]
    by_dt = np.argsort(dt[ref_idx], kind="stable")
    _, first = np.unique(est_idx[by_dt], return_index=True)
    keep = by_dt[first]
    ref_idx, est_idx = ref_idx[keep], est_idx[keep]
    by_time = np.argsort(ref[ref_idx], kind="stable")
    return ref_idx[by_time], est_idx[by_time]


def align_se2(reference_xy: np.ndarray, estimate_xy: np.ndarray) -> Pose2:
    """Least-squares rotation and translation mapping ``estimate_xy`` onto ``reference_xy`` (N×2 each).

    In 2-D the SVD of Umeyama's method reduces to one ``atan2`` of the summed
    cross and dot products of the centred point sets.
    """
    ref = np.asarray(reference_xy, dtype=float)
    est = np.asarray(estimate_xy, dtype=float)
    ref_mean, est_mean = ref.mean(axis=0), est.mean(axis=0)
    r, e = ref - ref_mean, est - est_mean
    theta = math.atan2(float(np.sum(e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0])), float(np.sum(e * r)))
    c, s = math.cos(theta), math.sin(theta)
    tx = ref_mean[0] - (c * est_mean[0] - s * est_mean[1])
    ty = ref_mean[1] - (s * est_mean[0] + c * est_mean[1])
    return Pose2(float(tx), float(ty), theta)


def absolute_trajectory_error(
    reference: Trajectory, estimate: Trajectory, max_dt: float = DEFAULT_MAX_DT
) -> AbsoluteTrajectoryError:
    """Position error after aligning the estimate to the reference with the best rigid motion."""
    ref, est = _matched(reference, estimate, max_dt)
    alignment = align_se2(ref[:, :2], est[:, :2])
    errors = np.linalg.norm(alignment.transform_points(est[:, :2]) - ref[:, :2], axis=1)
    return AbsoluteTrajectoryError(
        rmse=float(np.sqrt(np.mean(errors**2))),
        mean=float(np.mean(errors)),
        median=float(np.median(errors)),
        max=float(np.max(errors)),
        pairs=len(errors),
        alignment=alignment,
    )


def relative_motion_error(
    reference: Trajectory, estimate: Trajectory, max_dt: float = DEFAULT_MAX_DT
) -> RelativeMotionError:
    """Kümmerle et al.'s error of the motion between consecutive matched reference poses."""
    ref, est = _matched(reference, estimate, max_dt)
    error = _between(_between(ref[:-1], ref[1:]), _between(est[:-1], est[1:]))
    translation = np.hypot(error[:, 0], error[:, 1])
    rotation = np.abs(error[:, 2])
    return RelativeMotionError(
        translation_mean=float(np.mean(translation)),
        translation_std=float(np.std(translation)),
        rotation_mean=float(np.mean(rotation)),
        rotation_std=float(np.std(rotation)),
        pairs=len(error),
    )


def _matched(reference: Trajectory, estimate: Trajectory, max_dt: float) -> tuple[np.ndarray, np.ndarray]:
    ref_idx, est_idx = associate(reference.stamps, estimate.stamps, max_dt)
    if len(ref_idx) < 2:
        raise MetricsError(
            f"only {len(ref_idx)} of {len(reference.stamps)} reference poses have an estimate "
            f"within {max_dt} s; at least 2 are needed"
        )
    return np.asarray(reference.poses, float)[ref_idx], np.asarray(estimate.poses, float)[est_idx]


def _between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``a⁻¹ ⊕ b`` for N×3 arrays of ``x, y, theta`` (``Pose2.between``, vectorised)."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    dtheta = np.mod(b[:, 2] - a[:, 2] + np.pi, 2.0 * np.pi) - np.pi
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy, dtheta))
