"""Loop-closure detection and verification against submaps of past keyframes.

The search window comes from the current pose's marginal covariance (iSAM2):
``window_sigmas`` standard deviations in translation and heading, clipped to
configured bounds. Candidates are past keyframes (at least ``min_travel`` back
along the path) that the current pose could be near within that window. Each
candidate's window is narrowed to the uncertainty of the chain of odometry and
scan matches between the two, which bounds their relative uncertainty from
above: a corridor's doors repeat every few metres, but eight metres of
well-matched path cannot put the pose six metres off.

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

When the pose is so uncertain that the window cannot cover it (``window_sigmas``
standard deviations beyond the largest translation window), the place is
recognised instead: the past keyframes within that reach whose surroundings look
most alike (``graphslam.place_recognition``) are verified by a correlative search
around the place and heading the recognition gives (steps 2 and 3). The
descriptors are compared only at the relative headings the pose's marginal
allows: a corridor seen from its other end looks as alike as from the right one,
and the reversed heading would crowd out the right one.

A recognised place is verified only when it is plausible *relative to the
candidate*: the pose's uncertainty relative to it, bounded by the difference of
their marginals, must cover the correction. A corridor looks the same ten metres
further on, but ten metres of path do not drift by ten. (The bound holds along a
chain; loop closures between the two can make it too tight, which is why it only
screens recognitions and not the local searches: on MIT it refused right ones.)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.types import Pose2
from graphslam.backend import Chain
from graphslam.correlative import correlative_search
from graphslam.place_recognition import PlaceIndex, PlaceRecognitionConfig
from graphslam.registration import Alignment, PointMap, Registrar, RegistrationConfig


class LoopClosureConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="look for loop closures at all")
    check_every: int = Field(2, ge=1, description="look for loop closures on every n-th keyframe")
    final_pass: bool = Field(
        True, description="offline end of run: look once more along the whole path, from the final estimate, for "
        "the loops the online estimate had drifted too far to close"
    )
    final_pass_correction: tuple[float, float] = Field(
        (0.1, 0.05), description="the end-of-run look accepts closures moving the final estimate by less [m, rad]: "
        "that estimate holds every loop already, so a match that still moves it further disagrees with it"
    )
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
    confirm_within: int = Field(
        16, ge=1, description="keyframes in which a searched closure must be confirmed: about five searches at "
        "`search_every` 3, where a corridor's ambiguity test refuses many"
    )
    confirm_tolerance: tuple[float, float] = Field((0.3, 0.05), description="agreement of two world corrections [m, rad]")
    place_recognition: PlaceRecognitionConfig = Field(default_factory=PlaceRecognitionConfig)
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


def uncertainty(covariance: np.ndarray, config: LoopClosureConfig) -> tuple[float, float]:
    """``window_sigmas`` standard deviations of a pose's 3×3 marginal covariance: along its most uncertain
    direction [m] (the largest eigenvalue does not depend on the frame) and in heading [rad]."""
    cov = np.asarray(covariance)
    sigma_t = math.sqrt(max(float(np.linalg.eigvalsh(cov[:2, :2])[-1]), 0.0))
    sigma_r = math.sqrt(max(float(cov[2][2]), 0.0))
    return config.window_sigmas * sigma_t, config.window_sigmas * sigma_r


def relative_uncertainty(
    covariance: np.ndarray, heading: float, older: np.ndarray, older_heading: float, config: LoopClosureConfig
) -> tuple[float, float]:
    """``window_sigmas`` standard deviations [m, rad] of a pose relative to an older one on its path, bounded
    from above by the difference of their marginals (body frames, turned into the world frame): along a
    chain the newer marginal is the older one carried forward plus the chain's own, and what they share
    cancels in the relative pose."""

    def world(cov: np.ndarray, theta: float) -> np.ndarray:
        c, s = math.cos(theta), math.sin(theta)
        rot = np.array([[c, -s], [s, c]])
        return rot @ np.asarray(cov)[:2, :2] @ rot.T

    gap = np.zeros((3, 3))
    gap[:2, :2] = world(covariance, heading) - world(older, older_heading)
    gap[2, 2] = covariance[2][2] - older[2][2]
    return uncertainty(gap, config)


def chain_window(chain: Chain, poses: np.ndarray, older: int, k: int, config: LoopClosureConfig) -> tuple[float, float]:
    """Translation and heading [m, rad] around keyframe ``k``'s estimate that hold ``window_sigmas`` standard
    deviations of where the ``chain`` alone puts it relative to keyframe ``older``'s estimate (``poses``: the
    current estimates). Every other factor only adds information, so this bounds their relative uncertainty
    however the loops between them closed; the chain's own relative pose is its centre, so a window around an
    estimate that other factors moved away from it grows by that move.

    Each link's covariance is carried to ``k`` at the current estimates, to first order, and the links' errors
    are summed as if they could be fully correlated (the standard deviation of a sum is at most the sum of
    theirs): successive scans are matched against the same local map, so their errors are not independent,
    and a random walk would claim too little."""
    links = slice(older + 1, k + 1)
    cov = chain.covariance[links]
    c, s = np.cos(poses[links, 2]), np.sin(poses[links, 2])
    lx, ly = poses[k, 0] - poses[links, 0], poses[k, 1] - poses[links, 1]
    # a heading error at link m swings k about keyframe m: by the lever turned a right angle, here in m's frame
    # (the largest eigenvalue of a translation block does not depend on the frame)
    ux, uy = s * lx - c * ly, c * lx + s * ly
    a = cov[:, 0, 0] + 2 * cov[:, 0, 2] * ux + cov[:, 2, 2] * ux**2
    d = cov[:, 1, 1] + 2 * cov[:, 1, 2] * uy + cov[:, 2, 2] * uy**2
    b = cov[:, 0, 1] + cov[:, 0, 2] * uy + cov[:, 1, 2] * ux + cov[:, 2, 2] * ux * uy
    largest = 0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + b**2)  # of each link's 2×2 translation share
    sigma_t = float(np.sqrt(np.maximum(largest, 0.0)).sum())
    sigma_r = float(np.sqrt(np.maximum(cov[:, 2, 2], 0.0)).sum())
    estimated = Pose2(*poses[older]).between(Pose2(*poses[k]))
    moved = estimated.between(Pose2(*chain.poses[older]).between(Pose2(*chain.poses[k])))  # by the loops' factors
    return (
        config.window_sigmas * sigma_t + math.hypot(moved.x, moved.y),
        config.window_sigmas * sigma_r + abs(math.remainder(moved.theta, 2 * math.pi)),
    )


def window(reach: tuple[float, float], config: LoopClosureConfig) -> tuple[float, float]:
    """Translation and heading search windows: a pose's ``uncertainty`` clipped to the bounds."""
    t, r = reach
    (t_lo, t_hi), (r_lo, r_hi) = config.translation_window, config.heading_window
    return min(max(t, t_lo), t_hi), min(max(r, r_lo), r_hi)


class LoopCloser:
    """Finds past keyframes near the current one and verifies them (see the module's docstring)."""

    def __init__(self, config: LoopClosureConfig, search: bool = True) -> None:
        """``search``: False accepts only plain closures, those that agree with the estimate (no correlative
        search, no place recognition): for a second look from an estimate that is already the best there is."""
        self.config = config
        self._searching = search
        self._registrar = Registrar(config.registration)
        self._last_search = -(10**9)
        self._last_recognition = -(10**9)
        self._places = PlaceIndex(config.place_recognition)
        self._pending: LoopClosure | None = None
        self.accepted = 0
        self.rejected = 0
        self.ambiguous = 0
        self.unconfirmed = 0
        self.recognised = 0  # places recognised beyond the window and verified
        self.implausible = 0  # recognised places beyond the uncertainty relative to them, not verified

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
        covariance: np.ndarray, marginal: Callable[[int], np.ndarray] | None = None, chain: Chain | None = None,
    ) -> list[LoopClosure]:
        """Verified loop closures for keyframe ``k`` (see the module's docstring).

        ``poses``: every keyframe's estimate as rows ``x, y, theta``; ``covariance``:
        keyframe ``k``'s marginal covariance; ``marginal(i)``: an older keyframe's (None:
        older keyframes are taken as exact); ``chain``: the keyframes linked by odometry and scan
        matches alone (``PoseGraph.chain``; None: windows come from the marginal only).
        """
        c = self.config
        if self._pending is not None and k - self._pending.keyframe > c.confirm_within:
            self._pending = None
            self.unconfirmed += 1
        guess = Pose2(*poses[k])
        t_reach, r_reach = uncertainty(covariance, c)  # unclipped: recognition takes over beyond the window
        t_window, h_window = window((t_reach, r_reach), c)
        points = points[np.hypot(points[:, 0], points[:, 1]) <= c.match_range]
        closures: list[LoopClosure] = []
        old = int(np.searchsorted(travel[: k + 1], travel[k] - c.min_travel, side="right"))  # keyframes before are old
        reach = c.overlap_radius + t_window
        for cand in self.candidates(k, poses, travel, reach):
            near = math.hypot(*(poses[cand, :2] - poses[k, :2])) <= c.overlap_radius
            if not (near or self._searching):
                continue  # only a search could verify it
            submap = self._submap(cand, keyframe_points[:old], poses)
            found = self._plain(k, cand, points, submap, guess) if near else None
            if found is None and self._searching and k - self._last_search >= c.search_every:
                self._last_search = k
                t, h = t_window, h_window
                if chain is not None:  # narrowed to what the chain between the two allows
                    (t_lo, _), (r_lo, _) = c.translation_window, c.heading_window
                    t_chain, h_chain = chain_window(chain, poses, cand, k, c)
                    t, h = min(t, max(t_chain, t_lo)), min(h, max(h_chain, r_lo))
                found = self._search(k, cand, points, submap, guess, guess, t, h)
            self._admit(found, closures)
        recognising = self._searching and c.place_recognition.enabled
        if recognising and t_reach > c.translation_window[1] and k - self._last_recognition >= c.search_every:
            self._last_recognition = k
            self._describe(k, keyframe_points, poses)
            far = c.overlap_radius + t_reach
            recognised = self._recognise(
                k, guess, points, keyframe_points[:old], poses, covariance, r_reach, marginal, reach, far
            )
            for found in recognised:
                self._admit(found, closures)
        self.accepted += len(closures)
        return closures

    def _admit(self, found: LoopClosure | None, closures: list[LoopClosure]) -> None:
        """A verified closure goes to ``closures``; a searched one only with the pending claim it confirms."""
        if found is None:
            self.rejected += 1
        elif not found.searched:
            closures.append(found)
        elif self._pending is not None and self._pending.keyframe < found.keyframe and self._agree(self._pending, found):
            closures += [self._pending, found]
            self._pending = None
        else:
            self._pending = found  # the newest claim waits for its confirmation

    def _describe(self, k: int, keyframe_points: list[np.ndarray], poses: np.ndarray) -> None:
        """Place descriptors of the keyframes up to ``k`` not described yet: each one's scan and its
        predecessors', in its frame. Only needed once the pose is lost, so only made then."""
        n = self.config.place_recognition.keyframes
        for i in range(len(self._places), k + 1):
            here = Pose2(*poses[i]).inverse()
            span = range(max(0, i - n), i + 1)
            self._places.add(np.vstack([here.compose(Pose2(*poses[j])).transform_points(keyframe_points[j]) for j in span]))

    def _recognise(
        self, k: int, guess: Pose2, points: np.ndarray, old_points: list[np.ndarray], poses: np.ndarray,
        covariance: np.ndarray, turn_reach: float, marginal: Callable[[int], np.ndarray] | None, near: float,
        far: float,
    ) -> list[LoopClosure | None]:
        """Searched closures against the old keyframes between ``near`` and ``far`` of keyframe ``k``'s
        estimate ``guess`` that look most like its place and are plausible relative to it (None for those
        that fail verification). ``turn_reach``: the heading ``uncertainty`` of ``covariance``."""
        c, pc = self.config, self.config.place_recognition
        d = np.hypot(poses[: len(old_points), 0] - poses[k, 0], poses[: len(old_points), 1] - poses[k, 1])
        eligible = np.nonzero((d > near) & (d <= far))[0]
        # a heading beyond what the pose's own marginal allows would be implausible below anyway
        expected = guess.theta - poses[eligible, 2]
        tolerance = max(turn_reach, c.heading_window[0]) + pc.heading_window
        found: list[LoopClosure | None] = []
        for place in self._places.query(k, eligible, expected, tolerance):
            if len(found) == pc.candidates:
                break
            x, y, theta = poses[place.keyframe]
            prior = Pose2(float(x), float(y), float(theta) + place.heading)
            if marginal is not None:  # what the uncertainty relative to the place must explain
                t_rel, r_rel = relative_uncertainty(covariance, guess.theta, marginal(place.keyframe), float(theta), c)
                shift = d[place.keyframe] - c.overlap_radius
                turn = abs(math.remainder(prior.theta - guess.theta, 2 * math.pi)) - pc.heading_window
                if shift > max(t_rel, c.translation_window[0]) or turn > max(r_rel, c.heading_window[0]):
                    self.implausible += 1
                    continue
            submap = self._submap(place.keyframe, old_points, poses)
            closure = self._search(k, place.keyframe, points, submap, prior, guess, pc.translation_window, pc.heading_window)
            self.recognised += closure is not None
            found.append(closure)
        return found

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

    def _search(
        self, k, candidate, points, submap: PointMap, prior: Pose2, guess: Pose2, t_window: float, h_window: float
    ) -> LoopClosure | None:
        """Correlative search over the window around ``prior``, then ICP; None unless it fits and is unambiguous.
        ``guess``: the keyframe's estimate."""
        c = self.config
        reference = submap.points()
        coarse = correlative_search(points, reference, prior, t_window, h_window, 0.2, math.radians(2.0), 0.2)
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
