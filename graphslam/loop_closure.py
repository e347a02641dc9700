"""Loop-closure detection and verification against submaps of past keyframes.

A candidate is a past keyframe near the current estimate. It is verified by
registering the current keyframe's scan against a submap of the keyframes around
the candidate, first from the current estimate (coarse, then fine ICP).

On a long loop the estimate drifts further than ICP's basin of convergence, so when
that fails a coarse global search (``coarse_match``: heading from wall directions,
translation by correlation) proposes start poses within a window. Such a closure
is a bigger claim — it moves the robot by up to metres and tens of degrees — so
it is held back until the next loop check confirms it: the next keyframe must
match its own candidate from an estimate corrected the same way. Two independent
scans agreeing on one correction rarely happens by accident.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.types import Pose2
from graphslam.coarse_match import coarse_starts, segment_directions
from graphslam.registration import Alignment, PointMap, Registrar, RegistrationConfig


class LoopClosureConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    enabled: bool = True
    search_radius: float = Field(2.5, gt=0, description="candidates lie within this distance of the current estimate [m]")
    min_travel: float = Field(8.0, ge=0, description="a candidate must be at least this far back along the path [m]")
    max_candidates: int = Field(2, ge=1, description="closest candidates verified per keyframe")
    check_every: int = Field(2, ge=1, description="look for loop closures on every n-th keyframe")
    submap_keyframes: int = Field(10, ge=0, description="keyframes either side of the candidate in its submap")
    coarse_correspondence_distance: float = Field(1.5, gt=0, description="first ICP pass, absorbs drift [m]")
    coarse_kernel: float = Field(0.5, gt=0)
    min_fitness: float = Field(0.6, ge=0, le=1, description="inlier fraction a closure needs to be accepted")
    max_correction: float = Field(3.0, gt=0, description="closures moving the pose further than this are refused [m]")
    coarse_search: bool = Field(True, description="search globally within the windows below when the plain attempt fails")
    coarse_heading_window: float = Field(0.7, gt=0, description="largest heading correction searched [rad]")
    coarse_translation_window: float = Field(3.0, gt=0, description="largest translation correction searched [m]")
    drift_per_metre: tuple[float, float] = Field(
        (0.02, 0.003), description="odometry drift bound [m/m, rad/m]: the windows shrink to what the path since the candidate allows"
    )
    coarse_search_every: int = Field(4, ge=1, description="keyframes between two coarse searches (they cost ~20 ms)")
    coarse_min_fitness: float = Field(0.75, ge=0, le=1, description="inlier fraction a closure found by coarse search needs")
    confirm_within: int = Field(6, ge=1, description="keyframes in which a coarse-search closure must be confirmed")
    confirm_tolerance: tuple[float, float] = Field((0.3, 0.05), description="agreement of two corrections [m, rad]")
    registration: RegistrationConfig = Field(
        default_factory=lambda: RegistrationConfig(correspondence_distance=0.3, covariance_scale=10.0),
        description="fine pass; closures are trusted less than consecutive matches (higher covariance_scale)",
    )


@dataclass(frozen=True, slots=True)
class LoopClosure:
    """Keyframe ``keyframe`` seen from ``candidate``'s submap: ``alignment.pose`` is its pose in the map."""

    candidate: int
    keyframe: int
    alignment: Alignment
    correction: Pose2  # estimate⁻¹ ⊕ aligned pose
    confirmed: bool = False  # found by coarse search and confirmed by a later keyframe


class LoopCloser:
    """Finds past keyframes near the current one and verifies them by registration."""

    def __init__(self, config: LoopClosureConfig, submap_radius: float) -> None:
        self.config = config
        self._registrar = Registrar(config.registration)
        self._radius = submap_radius
        self._last_coarse_search = -(10**9)
        self._pending: LoopClosure | None = None
        self.accepted = 0
        self.rejected = 0

    def candidates(self, k: int, poses: np.ndarray, travel: np.ndarray) -> list[int]:
        """Past keyframes within the search radius and at least ``min_travel`` back along the path.

        ``poses`` holds keyframe estimates as rows ``x, y, theta``; ``travel`` the path length at each.
        """
        c = self.config
        old = np.nonzero(travel[k] - travel[:k] >= c.min_travel)[0]
        if len(old) == 0:
            return []
        d = np.hypot(poses[old, 0] - poses[k, 0], poses[old, 1] - poses[k, 1])
        near = np.argsort(d)
        near = near[d[near] <= c.search_radius]
        picked: list[int] = []
        for i in old[near]:
            # skip candidates next to one already picked: they would verify the same place
            if all(abs(int(i) - j) > c.submap_keyframes for j in picked):
                picked.append(int(i))
            if len(picked) == c.max_candidates:
                break
        return picked

    def close(self, k: int, points: np.ndarray, travel: np.ndarray, keyframe_points: list[np.ndarray], poses: np.ndarray) -> list[LoopClosure]:
        """Verified loop closures for keyframe ``k``, plus a held-back one that ``k`` confirms.

        ``poses`` holds every keyframe's current estimate as rows ``x, y, theta``.
        """
        c = self.config
        if self._pending is not None and k - self._pending.keyframe > c.confirm_within:
            self._pending = None
            self.rejected += 1
        guess = Pose2(*poses[k])
        closures: list[LoopClosure] = []
        for cand in self.candidates(k, poses, travel):
            submap = self._submap(cand, keyframe_points, poses)
            found = self._attempt(k, cand, points, submap, guess, guess, c.min_fitness)
            if found is None and self._pending is not None and k > self._pending.keyframe:
                start = guess.compose(self._pending.correction)
                confirmed = self._attempt(k, cand, points, submap, start, guess, c.min_fitness)
                if confirmed is not None and self._agree(confirmed.correction, self._pending.correction):
                    closures += [replace(self._pending, confirmed=True), replace(confirmed, confirmed=True)]
                    self._pending = None
                    continue
            if found is not None:
                closures.append(found)
                continue
            self.rejected += 1
            if c.coarse_search and self._pending is None and k - self._last_coarse_search >= c.coarse_search_every:
                self._last_coarse_search = k
                self._pending = self._search(k, cand, points, submap, guess, keyframe_points, poses, travel[k] - travel[cand])
        self.accepted += len(closures)
        return closures

    def _around(self, candidate: int, count: int) -> range:
        """The keyframes of ``candidate``'s submap."""
        n = self.config.submap_keyframes
        return range(max(0, candidate - n), min(count, candidate + n + 1))

    def _submap(self, candidate: int, keyframe_points: list[np.ndarray], poses: np.ndarray) -> PointMap:
        submap = PointMap(self.config.registration, self._radius)
        for i in self._around(candidate, len(keyframe_points)):
            submap.add(Pose2(*poses[i]).transform_points(keyframe_points[i]))
        return submap

    def _attempt(self, k, candidate, points, submap, start: Pose2, guess: Pose2, min_fitness: float, coarse: bool = True) -> LoopClosure | None:
        c = self.config
        if coarse:
            start = self._registrar.align(points, submap, start, c.coarse_correspondence_distance, c.coarse_kernel).pose
        fine = self._registrar.align(points, submap, start)
        if fine.fitness >= min_fitness and fine.pose.distance(guess) <= c.max_correction:
            return LoopClosure(candidate, k, fine, guess.between(fine.pose))
        return None

    def _search(self, k, candidate, points, submap: PointMap, guess: Pose2, keyframe_points, poses, path: float) -> LoopClosure | None:
        c = self.config
        heading_window = min(c.coarse_heading_window, 0.05 + c.drift_per_metre[1] * path)
        translation_window = min(c.coarse_translation_window, 0.3 + c.drift_per_metre[0] * path)
        around = self._around(candidate, len(keyframe_points))
        directions = np.concatenate([np.mod(segment_directions(keyframe_points[i]) + poses[i, 2], math.pi) for i in around])
        starts = coarse_starts(points, guess, submap.points(), directions, heading_window, translation_window)
        tries = [self._attempt(k, candidate, points, submap, s, guess, c.coarse_min_fitness) for s in starts]
        tries = [t for t in tries if t is not None]
        return max(tries, key=lambda t: t.alignment.fitness) if tries else None

    def _agree(self, a: Pose2, b: Pose2) -> bool:
        dt, dr = self.config.confirm_tolerance
        d = a.between(b)
        return abs(d.x) <= dt and abs(d.y) <= dt and abs(d.theta) <= dr
