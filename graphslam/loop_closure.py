"""Loop-closure detection and verification against submaps of past keyframes.

The search window comes from the current pose's marginal covariance (iSAM2):
``window_sigmas`` standard deviations in translation and heading, clipped to
configured bounds. Candidates are past keyframes (at least ``min_travel`` back
along the path) that the current pose could be near within that window.

Each candidate is verified against a submap of the keyframes around it:

1. ICP from the current estimate. A match that moves the estimate by at most
   ``small_correction`` is accepted at once: it agrees with the odometry chain.
   Along a corridor ICP stays wherever it starts, but its point-to-line
   information carries nothing along the axis, so such a closure corrects the
   lateral position and the heading and leaves the axis to the chain.
2. Otherwise a correlative search over the whole window (coarse lattice, then a
   fine one around its best pose, then ICP). It must fit (score, fitness) and be
   unambiguous: the best pose away from the peak must score clearly less
   (``max_ambiguity``), which a corridor or a twin room does not.
3. A closure found that way corrects the estimate by up to metres. It is held
   back until a later keyframe, searching independently from its *own*
   estimate, finds a correction of the world that agrees with it (a two-closure
   consistency test, in the spirit of pairwise consistency maximisation); one
   that no later keyframe confirms expires. One wrong match, however good it
   looks, therefore never reaches the graph alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.types import Pose2
from graphslam.correlative import correlative_search
from graphslam.registration import Alignment, PointMap, Registrar, RegistrationConfig


class LoopClosureConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="look for loop closures at all")
    check_every: int = Field(2, ge=1, description="look for loop closures on every n-th keyframe")
    min_travel: float = Field(8.0, ge=0, description="a candidate must be at least this far back along the path [m]")
    overlap_radius: float = Field(2.5, gt=0, description="a place is revisited within this distance [m]")
    max_candidates: int = Field(2, ge=1, description="closest candidates verified per keyframe")
    submap_keyframes: int = Field(10, ge=0, description="keyframes either side of the candidate in its submap")
    match_range: float = Field(15.0, gt=0, description="closures are verified on returns up to this range [m]")
    window_sigmas: float = Field(3.0, gt=0, description="search window, in standard deviations of the current pose")
    translation_window: tuple[float, float] = Field((0.5, 6.0), description="least and largest translation window [m]")
    heading_window: tuple[float, float] = Field((0.1, 0.7), description="least and largest heading window [rad]")
    coarse_correspondence_distance: float = Field(1.0, gt=0, description="first ICP pass of a plain attempt [m]")
    coarse_kernel: float = Field(0.5, gt=0, description="robust kernel width of the first ICP pass [m]")
    min_fitness: float = Field(0.6, ge=0, le=1, description="ICP inlier fraction a closure needs")
    small_correction: tuple[float, float] = Field(
        (0.3, 0.05), description="closures moving the estimate by less [m, rad] are accepted without confirmation"
    )
    search_every: int = Field(3, ge=1, description="keyframes between two correlative searches")
    min_score: float = Field(0.5, ge=0, le=1, description="mean point likelihood a correlative match needs")
    max_ambiguity: float = Field(0.85, gt=0, le=1, description="best score away from the peak over the peak's, at most")
    confirm_within: int = Field(8, ge=1, description="keyframes in which a searched closure must be confirmed")
    confirm_tolerance: tuple[float, float] = Field((0.3, 0.05), description="agreement of two world corrections [m, rad]")
    registration: RegistrationConfig = Field(
        default_factory=lambda: RegistrationConfig(correspondence_distance=0.3, effective_points=2.0),
        description="the fine ICP pass of a closure's verification; a submap's points carry the errors of its "
        "keyframes' poses, so a closure is worth half a scan match (calibrated like the front end)",
    )


@dataclass(frozen=True, slots=True)
class LoopClosure:
    """Keyframe ``keyframe`` seen from ``candidate``'s submap: ``alignment.pose`` is its pose in the map."""

    candidate: int
    keyframe: int
    alignment: Alignment
    estimate: Pose2  # the keyframe's estimate when it was verified
    searched: bool = False  # found by the correlative search (confirmed by a second one before it is returned)


def window(covariance: np.ndarray, heading: float, config: LoopClosureConfig) -> tuple[float, float]:
    """Translation and heading search windows from a pose's 3×3 marginal covariance (body frame)."""
    c, s = math.cos(heading), math.sin(heading)
    rot = np.array([[c, -s], [s, c]])
    world = rot @ np.asarray(covariance)[:2, :2] @ rot.T
    sigma_t = math.sqrt(max(float(np.linalg.eigvalsh(world)[-1]), 0.0))
    sigma_r = math.sqrt(max(float(covariance[2][2]), 0.0))
    (t_lo, t_hi), (r_lo, r_hi) = config.translation_window, config.heading_window
    n = config.window_sigmas
    return min(max(n * sigma_t, t_lo), t_hi), min(max(n * sigma_r, r_lo), r_hi)


class LoopCloser:
    """Finds past keyframes near the current one and verifies them (see the module's docstring)."""

    def __init__(self, config: LoopClosureConfig) -> None:
        self.config = config
        self._registrar = Registrar(config.registration)
        self._last_search = -(10**9)
        self._pending: LoopClosure | None = None
        self.accepted = 0
        self.rejected = 0
        self.ambiguous = 0
        self.unconfirmed = 0

    def candidates(self, k: int, poses: np.ndarray, travel: np.ndarray, reach: float) -> list[int]:
        """Past keyframes at least ``min_travel`` back along the path and within ``reach`` of keyframe ``k``."""
        c = self.config
        old = np.nonzero(travel[k] - travel[:k] >= c.min_travel)[0]
        if len(old) == 0:
            return []
        d = np.hypot(poses[old, 0] - poses[k, 0], poses[old, 1] - poses[k, 1])
        near = np.argsort(d, kind="stable")
        near = near[d[near] <= reach]
        picked: list[int] = []
        for i in old[near]:
            # skip candidates next to one already picked: they would verify the same place
            if all(abs(int(i) - j) > c.submap_keyframes for j in picked):
                picked.append(int(i))
            if len(picked) == c.max_candidates:
                break
        return picked

    def close(
        self, k: int, points: np.ndarray, travel: np.ndarray, keyframe_points: list[np.ndarray], poses: np.ndarray,
        covariance: np.ndarray,
    ) -> list[LoopClosure]:
        """Verified loop closures for keyframe ``k`` (see the module's docstring).

        ``poses``: every keyframe's estimate as rows ``x, y, theta``; ``covariance``:
        keyframe ``k``'s marginal covariance.
        """
        c = self.config
        if self._pending is not None and k - self._pending.keyframe > c.confirm_within:
            self._pending = None
            self.unconfirmed += 1
        guess = Pose2(*poses[k])
        t_window, h_window = window(covariance, guess.theta, c)
        points = points[np.hypot(points[:, 0], points[:, 1]) <= c.match_range]
        closures: list[LoopClosure] = []
        old = int(np.searchsorted(travel[: k + 1], travel[k] - c.min_travel, side="right"))  # keyframes before are old
        for cand in self.candidates(k, poses, travel, c.overlap_radius + t_window):
            submap = self._submap(cand, keyframe_points[:old], poses)
            near = math.hypot(*(poses[cand, :2] - poses[k, :2])) <= c.overlap_radius
            found = self._plain(k, cand, points, submap, guess) if near else None
            if found is None and k - self._last_search >= c.search_every:
                self._last_search = k
                found = self._search(k, cand, points, submap, guess, t_window, h_window)
            if found is None:
                self.rejected += 1
            elif not found.searched:
                closures.append(found)
            elif self._pending is not None and self._pending.keyframe < k and self._agree(self._pending, found):
                closures += [self._pending, found]
                self._pending = None
            else:
                self._pending = found  # the newest claim waits for its confirmation
        self.accepted += len(closures)
        return closures

    def _submap(self, candidate: int, keyframe_points: list[np.ndarray], poses: np.ndarray) -> PointMap:
        """The keyframes around ``candidate`` among ``keyframe_points`` (only old ones: never the current scan's own)."""
        n = self.config.submap_keyframes
        submap = PointMap(self.config.registration, radius=1e6)  # a submap is small: nothing is dropped by distance
        span = range(max(0, candidate - n), min(len(keyframe_points), candidate + n + 1))
        submap.add(np.vstack([Pose2(*poses[i]).transform_points(keyframe_points[i]) for i in span]))
        return submap

    def _closure(self, k: int, candidate: int, alignment: Alignment, guess: Pose2, searched: bool) -> LoopClosure:
        return LoopClosure(candidate, k, alignment, guess, searched)

    def _plain(self, k, candidate, points, submap: PointMap, guess: Pose2) -> LoopClosure | None:
        """ICP from the estimate, accepted only when it barely moves it."""
        c = self.config
        start = self._registrar.refine(points, submap, guess, c.coarse_correspondence_distance, c.coarse_kernel)
        fine = self._registrar.align(points, submap, start)
        moved = guess.between(fine.pose)
        small_t, small_r = c.small_correction
        if fine.fitness < c.min_fitness or math.hypot(moved.x, moved.y) > small_t or abs(moved.theta) > small_r:
            return None
        return self._closure(k, candidate, fine, guess, searched=False)

    def _search(self, k, candidate, points, submap: PointMap, guess: Pose2, t_window: float, h_window: float) -> LoopClosure | None:
        """Correlative search over the window, then ICP; None unless it fits and is unambiguous."""
        c = self.config
        reference = submap.points()
        coarse = correlative_search(points, reference, guess, t_window, h_window, 0.2, math.radians(2.0), 0.2)
        if coarse is None or coarse.score < c.min_score:
            return None
        if coarse.ambiguity > c.max_ambiguity:
            self.ambiguous += 1
            return None
        fine = correlative_search(points, reference, coarse.pose, 0.3, math.radians(3.0), 0.05, math.radians(0.5), 0.05)
        aligned = self._registrar.align(points, submap, fine.pose if fine is not None else coarse.pose)
        if aligned.fitness < c.min_fitness:
            return None
        return self._closure(k, candidate, aligned, guess, searched=True)

    def _agree(self, a: LoopClosure, b: LoopClosure) -> bool:
        """Two closures claim the same correction of the world: ``a``'s, applied to ``b``'s estimate,
        puts ``b`` where ``b``'s own match does (within ``confirm_tolerance``)."""
        dt, dr = self.config.confirm_tolerance
        correction = a.alignment.pose.compose(a.estimate.inverse())
        d = correction.compose(b.estimate).between(b.alignment.pose)
        return math.hypot(d.x, d.y) <= dt and abs(d.theta) <= dr
