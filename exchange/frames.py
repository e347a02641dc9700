"""Peers' frames when robots do not share one (issue 11, ``protocol.frames: unknown``).

Each robot keeps its own world frame (its start pose is the origin) and, per
peer j, estimates ``T_ij``: the peer's frame origin in its own. Sightings come
first (``exchange.frame_solver``): the hexagon arena is six-fold symmetric, so
map matching alone cannot tell which corner is which. A sighting estimate
stands only when enough sightings agree (chi² gate), the peer moved far enough
for the rotation to be observable, and GTSAM's marginal sigmas are small. Map
messages then refine it by a bounded map-to-map match and confirm it (or the
sightings alone do, when the maps cannot judge); an estimate too loose for the
sightings alone, or from a peer that only drove straight (a wrong robot driving
straight at the same speed fits as well), waits for a map match. A confirmed
frame whose maps stop agreeing is withdrawn and estimated afresh.

The agent calls all of this under its own lock; nothing here locks.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.pose_history import PoseHistory
from common.types import Pose2, Sighting, wrap_angle
from exchange.frame_solver import Correspondence, FrameSolution, solve_frame
from occupancy import MapImage
from occupancy.map_matching import MapMatchConfig, map_agreement, match_maps

Status = Literal["unknown", "estimated", "confirmed"]
_NEEDS_MAP = "needs a map match (too uncertain or too straight a path for the sightings alone)"


class FrameAlignmentConfig(BaseModel):
    """How a robot estimates, confirms and withdraws its peers' frames."""

    model_config = ConfigDict(extra="forbid")

    range_sigma: float = Field(0.05, gt=0.0, description="camera range noise of a sighting (m)")
    bearing_sigma: float = Field(math.radians(2.0), gt=0.0, description="camera bearing noise of a sighting (rad)")
    own_position_sigma: float = Field(0.02, ge=0.0, description="own pose position noise at a sighting (m)")
    own_heading_sigma: float = Field(math.radians(1.0), ge=0.0, description="own pose heading noise at a sighting (rad)")
    peer_position_sigma: float = Field(0.03, ge=0.0, description="peer's shared pose position noise, interpolation included (m)")
    loss: Literal["cauchy", "huber"] = Field("cauchy", description="robust loss of the sighting factors")
    loss_k: float = Field(2.0, gt=0.0, description="robust loss width, in sigmas")
    chi2_gate: float = Field(13.8, gt=0.0, description="consistency test: a sighting whose squared whitened residual exceeds this is an outlier (13.8: 99.9 %, 2 DOF)")
    min_sightings: int = Field(10, ge=2, description="inlier sightings an estimate needs (2 s in view at 5 Hz)")
    min_inlier_fraction: float = Field(
        0.85, gt=0.0, le=1.0, description="share of the kept sightings the estimate must explain; a mixture of two "
        "robots under one id (10 % misidentified sightings) leaves about 25 % unexplained"
    )
    min_travel: float = Field(0.3, gt=0.0, description="the inliers' peer positions must span this much in the peer's frame (rotation observable) (m)")
    min_path_width: float = Field(0.05, ge=0.0, description="inlier peer positions closer to a straight line than this (sd across it) confirm only by a map match: "
                                  "two robots driving straight at one speed are rigidly alike, so a wrong robot's sightings would fit too (m)")
    max_sigma_xy: float = Field(0.05, gt=0.0, description="largest marginal position sigma of an estimate, where the peer was seen (m)")
    max_sigma_theta: float = Field(math.radians(2.0), gt=0.0, description="largest marginal heading sigma of an estimate (rad)")
    max_sigma_xy_map: float = Field(0.15, gt=0.0, description="a looser estimate up to this position sigma stands, but only a map match may confirm it (m)")
    max_sigma_theta_map: float = Field(math.radians(6.0), gt=0.0, le=math.radians(9.0), description="...and up to this heading sigma; 3 sigmas stay below the hexagon's 30° half-symmetry (rad)")
    min_interval: float = Field(0.2, ge=0.0, description="least time between two sightings kept per peer (s)")
    max_sightings: int = Field(200, ge=2, description="sightings kept per peer, oldest dropped (bounded memory)")
    max_pending: int = Field(50, ge=1, description="sightings per peer waiting for the peer's next pose message")
    solve_every: int = Field(5, ge=1, description="re-solve a peer's frame after this many new sightings")
    history: int = Field(400, ge=2, description="pose messages kept per peer")
    max_gap: float = Field(2.0, gt=0.0, description="interpolate a peer's pose only between messages at most this far apart (s)")
    max_peers: int = Field(256, ge=1, description="peers tracked at most; sightings of more are dropped as invalid")
    map_match: MapMatchConfig = Field(default_factory=MapMatchConfig, description="map-to-map matching (its windows are set from the estimate's sigmas)")
    window_sigmas: float = Field(3.0, gt=0.0, description="a refinement searches this many sigmas around the estimate")
    refine_gate: float = Field(
        11.3, gt=0.0, description="a map match refines the estimate only within this squared Mahalanobis distance "
        "of it (11.3: 99 %, 3 DOF); farther, the sightings' frame stands"
    )
    min_window_cells: int = Field(3, ge=1, description="...and at least this many cells")
    min_window_theta: float = Field(math.radians(2.0), gt=0.0, description="...and at least this heading (rad)")
    withdraw_agreement: float = Field(0.6, ge=0.0, le=1.0, description="a confirmed frame's map agreement below this (on enough overlap) is a collapse")
    withdraw_after: int = Field(3, ge=1, description="collapses in a row that withdraw a confirmed frame")


@dataclass(eq=False)
class _Peer:
    poses: PoseHistory
    sightings: deque  # of Correspondence, bounded by max_sightings
    pending: deque = field(default_factory=deque)  # of (Sighting, own Pose2)
    last_stamp: float = -math.inf  # of the last sighting kept or held
    new: int = 0  # sightings since the last solve
    status: Status = "unknown"
    estimate: FrameSolution | None = None  # the last solution, when it stands
    last: FrameSolution | None = None  # the last solution, standing or not
    why: str = "no sightings"
    needs_map: bool = False  # the estimate is too loose for the sightings alone to confirm it
    frame: Pose2 | None = None
    confirmed_at: float | None = None
    refined: bool = False
    used: int = 0
    flagged: set = field(default_factory=set)  # stamps of the kept sightings the last solve excluded
    retired_outliers: int = 0  # excluded sightings since dropped (memory bound, withdrawal)
    map_disagreements: int = 0
    collapses: int = 0
    withdrawals: int = 0


class FrameAligner:
    """One robot's estimates of its peers' frames (see the module docstring)."""

    def __init__(self, config: FrameAlignmentConfig | None = None) -> None:
        self.config = config or FrameAlignmentConfig()
        self._peers: dict[int, _Peer] = {}
        self._totals = dict.fromkeys(
            ("sightings_received", "dropped_unidentified", "dropped_invalid", "dropped_unbracketed", "dropped_pending_overflow", "thinned", "confirmations", "withdrawals", "map_disagreements", "refinements_refused"), 0
        )

    # --- inputs -------------------------------------------------------------
    def add_peer_pose(self, source_id: int, stamp: float, pose: Pose2) -> None:
        """A pose message of the peer (its frame); resolves the sightings waiting for it."""
        if not (_finite(stamp, pose.x, pose.y, pose.theta)):
            self._totals["dropped_invalid"] += 1
            return
        peer = self._peer(source_id)
        if peer is None:
            return
        peer.poses.add(stamp, pose)
        while peer.pending and peer.pending[0][0].stamp <= stamp:
            sighting, own = peer.pending.popleft()
            self._resolve(peer, sighting, own)
        self._maybe_solve(peer)

    def add_sighting(self, sighting: Sighting, own_pose: Pose2) -> None:
        """The camera saw ``sighting.robot_id`` while this robot was at ``own_pose`` (own frame)."""
        self._totals["sightings_received"] += 1
        if sighting.robot_id is None:
            self._totals["dropped_unidentified"] += 1
            return
        values = (sighting.stamp, sighting.range, sighting.bearing, sighting.confidence, own_pose.x, own_pose.y, own_pose.theta)
        if not _finite(*values) or sighting.range <= 0.0 or sighting.confidence <= 0.0:
            self._totals["dropped_invalid"] += 1
            return
        peer = self._peer(sighting.robot_id)
        if peer is None:
            return
        if peer.status == "confirmed":
            return  # the frame stands until its maps disagree; sightings are not needed
        if sighting.stamp - peer.last_stamp < self.config.min_interval:
            self._totals["thinned"] += 1
            return
        peer.last_stamp = sighting.stamp
        latest = peer.poses.latest
        if latest is None or sighting.stamp > latest[0]:
            if len(peer.pending) >= self.config.max_pending:
                peer.pending.popleft()
                self._totals["dropped_pending_overflow"] += 1
            peer.pending.append((sighting, own_pose))
            return
        self._resolve(peer, sighting, own_pose)
        self._maybe_solve(peer)

    def check_map(self, source_id: int, image: MapImage, local: MapImage | None, stamp: float) -> Pose2 | None:
        """A map message from the peer: refine and confirm an estimate, or watch a confirmed frame
        for collapse. Returns the confirmed frame, or None."""
        peer = self._peers.get(source_id)
        if peer is None or peer.status == "unknown":
            return None
        if peer.status == "estimated":
            assert peer.estimate is not None
            match = None if local is None else match_maps(local, image, peer.estimate.pose, self._window(peer.estimate, image))
            if match is not None and match.accepted and self._consistent(peer.estimate, match.pose):
                self._confirm(peer, match.pose, stamp, refined=True)
            elif peer.needs_map and (match is None or match.reason != "low_agreement"):
                return None  # too loose to stand on the sightings alone: wait for a map that can judge
            elif match is None or match.accepted or match.reason in ("too_little_overlap", "empty_map", "ambiguous"):
                self._confirm(peer, peer.estimate.pose, stamp, refined=False)  # the map cannot judge: the sightings stand
            else:
                peer.map_disagreements += 1
                self._totals["map_disagreements"] += 1
                return None
            return peer.frame
        if local is None:
            return peer.frame
        if not peer.refined and peer.estimate is not None:  # confirmed on the sightings alone: the first map that
            match = match_maps(local, image, peer.frame, self._window(peer.estimate, image))  # can judge decides
            if match.accepted and self._consistent(peer.estimate, match.pose):
                peer.frame, peer.refined = match.pose, True
            elif match.accepted:
                self._totals["refinements_refused"] += 1  # the match slid where the sightings say it cannot be
            elif match.reason == "low_agreement":
                peer.map_disagreements += 1
                self._totals["map_disagreements"] += 1
                self._withdraw(peer)
                return None
        overlap, agreement = map_agreement(local, image, peer.frame, self.config.map_match.min_overlap_walls)
        if overlap < self.config.map_match.min_overlap_cells:
            return peer.frame
        if agreement >= self.config.withdraw_agreement:
            peer.collapses = 0
            return peer.frame
        peer.collapses += 1
        if peer.collapses >= self.config.withdraw_after:
            self._withdraw(peer)
            return None
        return peer.frame

    # --- queries ------------------------------------------------------------
    def status(self, source_id: int) -> Status:
        peer = self._peers.get(source_id)
        return "unknown" if peer is None else peer.status

    def frame(self, source_id: int) -> Pose2 | None:
        """The confirmed ``T``: the peer's frame in ours."""
        peer = self._peers.get(source_id)
        return None if peer is None else peer.frame

    def peer_pose(self, source_id: int) -> Pose2 | None:
        """The peer's latest shared pose in our frame (needs a confirmed frame)."""
        peer = self._peers.get(source_id)
        if peer is None or peer.frame is None or peer.poses.latest is None:
            return None
        return peer.frame.compose(peer.poses.latest[1])

    def stats(self) -> dict:
        """JSON-ready: per peer and totals."""
        peers = {str(sid): _peer_stats(p) for sid, p in sorted(self._peers.items())}
        outliers = sum(p["outliers"] for p in peers.values())
        return {"peers": peers, **self._totals, "outliers": outliers}

    # --- internals ----------------------------------------------------------
    def _peer(self, source_id: int) -> _Peer | None:
        peer = self._peers.get(source_id)
        if peer is None:
            if len(self._peers) >= self.config.max_peers:
                self._totals["dropped_invalid"] += 1
                return None
            c = self.config
            peer = self._peers[source_id] = _Peer(PoseHistory(c.history, c.max_gap), deque(maxlen=c.max_sightings))
        return peer

    def _resolve(self, peer: _Peer, sighting: Sighting, own: Pose2) -> None:
        """Pair the sighting with the peer's interpolated pose and keep it, or count it unbracketed."""
        at = peer.poses.at(sighting.stamp)
        if at is None:
            self._totals["dropped_unbracketed"] += 1
            return
        if len(peer.sightings) == peer.sightings.maxlen and peer.sightings[0].stamp in peer.flagged:
            peer.flagged.discard(peer.sightings[0].stamp)
            peer.retired_outliers += 1
        peer.sightings.append(self._correspondence(sighting, own, at))
        peer.new += 1

    def _correspondence(self, sighting: Sighting, own: Pose2, peer_pose: Pose2) -> Correspondence:
        """Where the peer was seen in our frame, and the covariance of that point against ``T(peer)``."""
        c = self.config
        seen = own.transform_points(sighting.position()[None])[0]
        phi = own.theta + sighting.bearing
        along = np.array([math.cos(phi), math.sin(phi)])
        across = np.array([-along[1], along[0]])
        cov = c.range_sigma**2 * np.outer(along, along)
        cov += sighting.range**2 * (c.bearing_sigma**2 + c.own_heading_sigma**2) * np.outer(across, across)
        cov += (c.own_position_sigma**2 + c.peer_position_sigma**2) * np.eye(2)
        return Correspondence(sighting.stamp, np.array([peer_pose.x, peer_pose.y]), seen, cov / min(sighting.confidence, 1.0))

    def _maybe_solve(self, peer: _Peer) -> None:
        c = self.config
        if peer.status == "confirmed" or peer.new < c.solve_every or len(peer.sightings) < c.min_sightings:
            return
        peer.new = 0
        pairs = list(peer.sightings)
        solution = solve_frame(pairs, c.loss, c.loss_k, c.chi2_gate)
        assert solution is not None  # min_sightings >= 2
        peer.flagged = {p.stamp for p, ok in zip(pairs, solution.inliers) if not ok}
        peer.used = int(solution.inliers.sum())
        peer.why = self._refusal(solution, pairs)
        peer.needs_map = peer.why == _NEEDS_MAP
        peer.last = solution
        peer.estimate = solution if peer.why in ("", _NEEDS_MAP) else None
        peer.status = "estimated" if peer.estimate is not None else "unknown"
        if peer.why == "":  # tight enough to stand on the sightings alone, until a map can judge it
            self._confirm(peer, solution.pose, pairs[-1].stamp, refined=False)

    def _refusal(self, solution: FrameSolution, pairs: list[Correspondence]) -> str:
        """Why the solution cannot stand as an estimate ("" when it can; ``_NEEDS_MAP`` when it stands
        for a map match to confirm, not for the sightings alone)."""
        c = self.config
        n = int(solution.inliers.sum())
        if n < c.min_sightings or n < c.min_inlier_fraction * len(pairs):
            return "inconsistent sightings"
        peer_xy = np.array([p.peer_xy for p, ok in zip(pairs, solution.inliers) if ok])
        span = float(np.max(np.hypot(*(peer_xy[:, None, :] - peer_xy[None, :, :]).transpose(2, 0, 1))))
        if span < c.min_travel:
            return "rotation unobservable (peer moved too little)"
        heading, position = solution.sigmas[2], solution.sigma_at(peer_xy.mean(axis=0))
        width = math.sqrt(max(float(np.linalg.eigvalsh(np.cov(peer_xy.T))[0]), 0.0))
        if heading <= c.max_sigma_theta and position <= c.max_sigma_xy and width >= c.min_path_width:
            return ""
        if heading <= c.max_sigma_theta_map and position <= c.max_sigma_xy_map:
            return _NEEDS_MAP
        return "too uncertain"

    def _window(self, estimate: FrameSolution, image: MapImage) -> MapMatchConfig:
        """The match's search window: ``window_sigmas`` of the estimate where the map's centre lands
        (the match searches around it), heading likewise, at least the configured minimum."""
        c = self.config
        x0, y0, x1, y1 = image.extent
        centre = estimate.sigma_at(np.array([(x0 + x1) / 2, (y0 + y1) / 2]))
        st = estimate.sigmas[2]
        return c.map_match.model_copy(
            update={
                "window_xy": max(c.window_sigmas * centre, c.min_window_cells * image.resolution),
                "window_theta": min(max(c.window_sigmas * st, c.min_window_theta), math.pi),
            }
        )

    def _consistent(self, estimate: FrameSolution, pose: Pose2) -> bool:
        """Whether a map match's frame is one the sightings allow: within ``refine_gate`` (squared
        Mahalanobis distance, 3 DOF) of their estimate. A match along a passage or a wall can slide
        where the walls look alike; the sightings know better."""
        delta = np.array([pose.x - estimate.pose.x, pose.y - estimate.pose.y, wrap_angle(pose.theta - estimate.pose.theta)])
        try:
            return float(delta @ np.linalg.solve(estimate.covariance, delta)) <= self.config.refine_gate
        except np.linalg.LinAlgError:
            return False

    def _confirm(self, peer: _Peer, frame: Pose2, stamp: float, refined: bool) -> None:
        peer.status, peer.frame, peer.confirmed_at, peer.refined, peer.collapses = "confirmed", frame, stamp, refined, 0
        self._totals["confirmations"] += 1

    def _withdraw(self, peer: _Peer) -> None:
        """The frame proved wrong: forget it and the sightings behind it, start again."""
        peer.status, peer.frame, peer.estimate, peer.last = "unknown", None, None, None
        peer.confirmed_at, peer.refined = None, False
        peer.sightings.clear()
        peer.pending.clear()
        peer.retired_outliers += len(peer.flagged)
        peer.flagged.clear()
        peer.new = peer.collapses = peer.used = 0
        peer.needs_map = False
        peer.why = "withdrawn"
        peer.withdrawals += 1
        self._totals["withdrawals"] += 1


def _peer_stats(p: _Peer) -> dict:
    sigmas = None
    if p.last is not None:  # also when they were too large to stand: the reason is in "why"
        sx, sy, st = p.last.sigmas
        sigmas = {"x": _json_float(sx), "y": _json_float(sy), "theta": _json_float(st)}
    return {
        "status": p.status,
        "why": p.why,
        "confirmed_at": p.confirmed_at,
        "T": None if p.frame is None else {"x": p.frame.x, "y": p.frame.y, "theta": p.frame.theta},
        "estimate": None if p.estimate is None else {"x": p.estimate.pose.x, "y": p.estimate.pose.y, "theta": p.estimate.pose.theta},
        "sigmas": sigmas,
        "sightings": len(p.sightings),
        "sightings_used": p.used,
        "outliers": len(p.flagged) + p.retired_outliers,
        "pending": len(p.pending),
        "pose_messages": len(p.poses),
        "refined": p.refined,
        "map_disagreements": p.map_disagreements,
        "withdrawals": p.withdrawals,
    }


def _json_float(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)
