"""One robot's side of the swarm protocol: the four maps and the receive rules.

State (thesis section 2.3): local map ``L`` (own scans), last accepted message
``A``, global received map ``R``, global map ``G``. The rules are docs/architecture.md's
"The swarm protocol"; the agent only reacts to what it is told (its own pose,
its local map, "I see a robot now") and to what arrives on its transport.

Frames: with ``frames: shared`` (the thesis) every robot's maps and poses are
in one world frame. With ``frames: unknown`` each robot's frame is its own start
pose; a peer's maps are ignored (``frame_unknown``) until ``exchange.frames``
has confirmed that peer's frame in ours, and are then transformed into our frame
before the distance gate, the RMSD gate and the merge. A peer's ``G`` already
holds third robots' data in the peer's frame, so one transform per sender suffices.

Gate reference: after the first acceptance ``R`` and ``A`` are the same image,
so "compare with ``A`` while one message is accepted, with ``R`` from then on"
is exactly "compare with ``R``" (``gate_reference="received"``, thesis ch. 3);
``"last_accepted"`` always compares with ``A`` (thesis ch. 2).
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from common.types import Pose2, Sighting
from exchange.codec import DEFAULT_MAX_PIXELS, decode, encode
from exchange.footprint import Footprint, geometry_refusal
from exchange.frames import FrameAligner, FrameAlignmentConfig
from exchange.freshness import SequenceTracker, start_epoch
from exchange.merge import merge, rmsd
from exchange.messages import DecodeError, MapMessage, PoseMessage
from exchange.signing import Ed25519Signing, Signing, swarm_signing
from exchange.stats import AgentStats, Decision, FrameConfirmation, Ignored
from exchange.transport import Transport
from occupancy import MapImage
from occupancy.transform import transform_map

log = logging.getLogger(__name__)

#: Why a received map message was not considered (keys of ``AgentStats.ignored``).
IGNORE_REASONS = (
    "own_id",
    "unknown_id",
    "too_many_sources",
    "no_pose",
    "no_own_pose",
    "frame_unknown",
    "too_far",
    "bad_geometry",
    "merge_error",
    "decode_error",
)
#: Refusals raised while decoding that are about the sender or the map's placement, not the bytes.
_ADMISSION = ("unknown_id", "too_many_sources", "bad_geometry")


class AgentConfig(BaseModel):
    """Protocol settings of one robot (thesis defaults)."""

    model_config = ConfigDict(extra="forbid")

    threshold: float = Field(8.0, ge=0.0, description="accept a message iff its RMSD to the reference is >= this (grey levels)")
    max_distance: float = Field(1.0, gt=0.0, description="ignore messages from robots farther than this (m)")
    gate_reference: Literal["received", "last_accepted"] = Field(
        "received", description="RMSD reference from the third message on: R (received) or A (the thesis' ch. 2 variant)"
    )
    swarm_ids: list[int] | None = Field(None, description="robot ids of the swarm; None accepts any id")
    map_update_interval: float = Field(2.0, gt=0.0, description="seconds between local-map re-rasterisations")
    swarm_id: str = Field("swarm", min_length=1, description="swarm name, in the key expressions and the header")
    key: str | None = Field(None, description="HMAC-SHA256 swarm key; None sends and accepts unsigned messages")
    signing_key_file: str | None = Field(
        None, description="this robot's Ed25519 private key (PEM file); with public_keys: per-robot signatures"
    )
    public_keys: dict[int, str] | None = Field(
        None, description="every robot's Ed25519 public key (base64 of the 32 raw bytes) by robot id"
    )
    epoch_file: str | None = Field(
        None, description="file keeping this robot's message epoch across restarts; None: the wall clock alone "
        "(graphslam robot: output.directory/epoch)"
    )
    max_pixels: int = Field(DEFAULT_MAX_PIXELS, gt=0, description="largest map image the decoder accepts")
    world_bound: float = Field(200.0, gt=0.0, description="refuse maps reaching farther than this from the origin (m)")
    max_canvas_cells: int = Field(
        2**20, gt=0, description="refuse a map whose union canvas with the robot's maps has more cells"
    )
    max_sources: int = Field(64, gt=0, description="without swarm_ids: the most senders kept track of")
    history: int = Field(1000, ge=0, description="the last decisions and ignored messages kept in the statistics")
    merge: Literal["thesis", "keep_occupied"] = Field(
        "thesis", description="keep_occupied: walls seen by one map only survive the merge (beyond the thesis)"
    )
    frames: Literal["shared", "unknown"] = Field(
        "shared", description="shared: every robot knows the others' start poses (the thesis); unknown: each robot's "
        "frame is its own start, peers' frames are estimated from sightings and map matching"
    )
    frame_alignment: FrameAlignmentConfig = Field(
        default_factory=FrameAlignmentConfig, description="the peer-frame estimation of frames: unknown"
    )

    @field_validator("swarm_id")
    @classmethod
    def _fits_header(cls, value: str) -> str:
        if len(value.encode("utf-8")) > 255 or "/" in value or "*" in value:
            raise ValueError("swarm_id must be at most 255 UTF-8 bytes without '/' or '*'")
        return value

    @field_validator("key")
    @classmethod
    def _not_empty(cls, value: str | None) -> str | None:
        if value is not None and not value:
            raise ValueError("an empty key would leave the swarm deaf; omit protocol.key for unsigned messages")
        return value

    @model_validator(mode="after")
    def _one_signing_scheme(self) -> AgentConfig:
        swarm_signing(self.key, self.signing_key_file, self.public_keys)  # ValueError: one line naming the problem
        return self

    def signing(self, robot_id: int) -> Signing | None:
        """The scheme robot ``robot_id`` signs and checks with; ``ValueError`` if its key is not the one listed."""
        signing = swarm_signing(self.key, self.signing_key_file, self.public_keys)
        if isinstance(signing, Ed25519Signing):
            signing.check_identity(robot_id)
        return signing


@dataclass(frozen=True)
class _Position:
    x: float
    y: float


class SwarmAgent:
    """The protocol state machine of robot ``robot_id``, talking through ``transport``.

    Thread-safe: transports may call back from their own threads. Messages are
    encoded and published under the lock, so they leave in sequence order.
    Received bytes are decoded outside the lock; the lock guards the state.
    ``grid_resolution`` is the robot's own cell size (``grid.resolution``): maps
    of another are refused. ``clock`` is this robot's clock, in the unit of its
    own stamps, when its peers' stamps come from other clocks (robots on separate
    machines): each peer's pose stamps are then moved onto it by the smallest
    "received now minus sent" seen from that peer, that is the clock offset plus
    the shortest delivery delay. None: every stamp is from one clock (simulator, replay).
    """

    def __init__(
        self, robot_id: int, config: AgentConfig, transport: Transport, grid_resolution: float = 0.05,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.robot_id = robot_id
        self.config = config
        self.grid_resolution = grid_resolution
        self.stats = AgentStats(history=config.history)
        self._transport = transport
        self._lock = threading.RLock()
        self._receive_lock = threading.Lock()  # one map reception at a time, so a commit never loses another
        self._tracker = SequenceTracker()
        self._signing = config.signing(robot_id)
        self._known_sources: set[int] = set()
        self._session = start_epoch(config.epoch_file)
        self._map_seq = 0
        self._pose_seq = 0
        self._local: MapImage | None = None
        self._local_stamp: float | None = None
        self._last_accepted: MapImage | None = None
        self._received: MapImage | None = None
        self._global: MapImage | None = None
        self._own_position: _Position | None = None
        self._peer_positions: dict[int, _Position] = {}
        self._frames = FrameAligner(config.frame_alignment) if config.frames == "unknown" else None
        self._clock = clock
        self._clock_offsets: dict[int, float] = {}  # peer -> own clock minus the peer's, delivery delay included
        self._confirmed_frames: dict[int, Pose2] = {}  # the frames last used, to log each new confirmation once
        transport.subscribe(self._on_map_bytes, self._on_pose_bytes)

    # --- the four maps ----------------------------------------------------
    @property
    def local_map(self) -> MapImage | None:
        return self._local

    @property
    def last_accepted(self) -> MapImage | None:
        return self._last_accepted

    @property
    def received_map(self) -> MapImage | None:
        return self._received

    @property
    def global_map(self) -> MapImage | None:
        return self._global

    # --- what the robot tells its agent -----------------------------------
    def set_pose(self, stamp: float, x: float, y: float, theta: float) -> None:
        """Record the robot's own pose estimate and share it on the pose topic.

        A non-finite pose (SLAM diverged) means the robot does not know where
        it is: it shares nothing and ignores maps (``no_own_pose``) until it does.
        """
        with self._lock:
            if not all(math.isfinite(v) for v in (x, y, theta)):
                self._own_position = None
                return
            self._own_position = _Position(x, y)
            message = PoseMessage(self.robot_id, self._pose_seq, stamp, x, y, theta, self.config.swarm_id, self._session)
            self._pose_seq += 1
            self._transport.publish_pose(encode(message, self._signing), stamp)

    def local_map_due(self, stamp: float) -> bool:
        """Whether ``map_update_interval`` has passed since the last ``set_local_map``."""
        return self._local_stamp is None or stamp - self._local_stamp >= self.config.map_update_interval

    def set_local_map(self, stamp: float, local_map: MapImage | None) -> None:
        """Replace ``L`` (None: the robot's SLAM is down) and rebuild ``G``."""
        with self._lock:
            self._global = self._global_of(self._received, local_map)  # first: a failing merge changes nothing
            self._local = local_map
            self._local_stamp = stamp

    def perceive(self, stamp: float) -> bool:
        """The robot sees another robot: publish ``G``. Returns whether a map was sent."""
        with self._lock:
            if self._global is None:
                return False
            message = MapMessage(self.robot_id, self._map_seq, stamp, self._global, self.config.swarm_id, self._session)
            self._map_seq += 1
            self.stats.maps_sent += 1
            self._transport.publish_map(encode(message, self._signing), stamp)  # in seq order
        return True

    @property
    def peers(self) -> list[int]:
        """Robots whose pose this agent has heard."""
        with self._lock:
            return sorted(self._peer_positions)

    def add_sighting(self, sighting: Sighting, own_pose: Pose2) -> None:
        """The camera sees another robot; ``own_pose`` is this robot's pose (its own frame) at ``sighting.stamp``."""
        with self._lock:
            self.stats.sightings += 1
            if self._frames is not None and sighting.robot_id not in (None, self.robot_id):
                self._frames.add_sighting(sighting, own_pose)
                self._note_frame(sighting.robot_id, self._frames.frame(sighting.robot_id), sighting.stamp)

    def stats_snapshot(self) -> dict:
        """``stats.to_dict()`` taken under the agent's lock (transports update stats from their threads);
        with ``frames: unknown`` also the frame alignment's state under ``frames``."""
        with self._lock:
            stats = self.stats.to_dict()
            if self._frames is not None:
                stats["frames"] = self._frames.stats()
            return stats

    def close(self) -> None:
        """Close the transport; the agent's maps and statistics stay readable."""
        self._transport.close()

    # --- what arrives -----------------------------------------------------
    def _decode(self, data: bytes, sender: str | None, expected: type[MapMessage | PoseMessage]):
        """Decode without the agent lock; a refusal is a ``DecodeError`` (also for the wrong topic)."""
        message = decode(
            data,
            key=self._signing,
            max_pixels=self.config.max_pixels,
            swarm_id=self.config.swarm_id,
            tracker=self._tracker,
            sender=sender,
            admit=self._admit,
            admit_geometry=self._geometry_refusal if expected is MapMessage else None,
        )
        if not isinstance(message, expected):
            raise DecodeError("wrong_topic", type(message).__name__)
        return message

    def _admit(self, source_id: int) -> str | None:
        """Refuse a sender before any state about it exists: not listed, or one too many."""
        if self.config.swarm_ids is not None:
            return None if source_id in self.config.swarm_ids else "unknown_id"
        if source_id not in self._known_sources:
            if len(self._known_sources) >= self.config.max_sources:
                return "too_many_sources"
            self._known_sources.add(source_id)
        return None

    def _geometry_refusal(self, footprint: Footprint) -> str | None:
        held = [Footprint.of(m) for m in (self._received, self._local) if m is not None]
        c = self.config
        return geometry_refusal(footprint, held, self.grid_resolution, c.world_bound, c.max_canvas_cells)

    def _on_pose_bytes(self, data: bytes, sender: str | None = None) -> None:
        try:
            message = self._decode(data, sender, PoseMessage)
        except DecodeError as exc:
            with self._lock:
                self.stats.decode_errors[exc.reason] += 1
            return
        if message.source_id == self.robot_id:
            return
        with self._lock:
            self.stats.poses_received += 1
            self._peer_positions[message.source_id] = _Position(message.x, message.y)
            if self._frames is not None:
                pose = Pose2(message.x, message.y, message.theta)
                self._frames.add_peer_pose(message.source_id, self._own_clock_stamp(message), pose)

    def _note_frame(self, source_id: int, frame: Pose2 | None, stamp: float) -> None:
        """Log a peer's frame in the statistics each time it is confirmed anew (or refined)."""
        if frame is None:
            self._confirmed_frames.pop(source_id, None)
        elif self._confirmed_frames.get(source_id) != frame:
            self._confirmed_frames[source_id] = frame
            self.stats.keep(self.stats.frame_confirmations, FrameConfirmation(stamp, source_id, frame.x, frame.y, frame.theta))

    def _own_clock_stamp(self, message: PoseMessage) -> float:
        """The message's stamp on this robot's clock (see the class docstring)."""
        if self._clock is None:
            return message.stamp
        offset = min(self._clock() - message.stamp, self._clock_offsets.get(message.source_id, math.inf))
        self._clock_offsets[message.source_id] = offset
        return message.stamp + offset

    def _on_map_bytes(self, data: bytes, sender: str | None = None) -> None:
        try:
            message = self._decode(data, sender, MapMessage)
        except DecodeError as exc:
            with self._lock:
                self._count_refusal(exc)
            return
        with self._receive_lock:
            with self._lock:
                source = self.stats.source(message.source_id)
                source.received += 1
                reason, image = self._screen(message)
                if reason:
                    self._count_ignored(message.stamp, message.source_id, reason)
                    return
                received, last_accepted, local = self._received, self._last_accepted, self._local
            try:  # the new state first, without the lock; committed only whole
                value, accepted, reason = self._decide(image, received, last_accepted)
                new_received = new_global = None
                if accepted:
                    new_received = image if received is None else self._merge(received, image)
                    new_global = self._global_of(new_received, local)
            except Exception as exc:  # noqa: BLE001 (any failure, a bug within the limits, keeps the old state)
                log.warning("map from robot %d not merged: %s: %s", message.source_id, type(exc).__name__, exc)
                with self._lock:
                    self._count_ignored(message.stamp, message.source_id, "merge_error")
                return
            with self._lock:
                self._commit(message, image, value, accepted, reason, new_received, new_global, local)

    def _count_refusal(self, exc: DecodeError) -> None:
        if exc.reason in _ADMISSION and exc.source_id is not None:
            if exc.reason == "bad_geometry":
                self.stats.source(exc.source_id).received += 1
            self._count_ignored(exc.stamp, exc.source_id, exc.reason)
        else:
            self.stats.decode_errors[exc.reason] += 1
            self.stats.ignored["decode_error"] += 1

    def _count_ignored(self, stamp: float, source_id: int, reason: str) -> None:
        if source_id in self.stats.per_source:
            self.stats.per_source[source_id].ignored[reason] += 1
        self.stats.ignored[reason] += 1
        self.stats.keep(self.stats.ignored_messages, Ignored(stamp, source_id, reason))

    def _screen(self, message: MapMessage) -> tuple[str | None, MapImage]:
        """Why the message is not considered (None: it is), and its map in this robot's frame."""
        if message.source_id == self.robot_id:
            return "own_id", message.image
        if self._own_position is None:
            return "no_own_pose", message.image
        peer = self._peer_positions.get(message.source_id)
        if peer is None:
            return "no_pose", message.image
        image = message.image
        if self._frames is not None:
            frame = self._frames.check_map(message.source_id, image, self._local, message.stamp)
            self._note_frame(message.source_id, frame, message.stamp)
            if frame is None:
                return "frame_unknown", image
            image = transform_map(image, frame)
            x, y = frame.transform_points(np.array([[peer.x, peer.y]]))[0]
            peer = _Position(float(x), float(y))
        if math.hypot(peer.x - self._own_position.x, peer.y - self._own_position.y) > self.config.max_distance:
            return "too_far", image
        if self._geometry_refusal(Footprint.of(image)):  # again: L may have grown since the decode
            return "bad_geometry", image
        return None, image

    def _decide(self, image: MapImage, received: MapImage | None, last_accepted: MapImage | None):
        if received is None:
            return None, True, "first_message"
        value = rmsd(image, received if self.config.gate_reference == "received" else last_accepted)
        accepted = value >= self.config.threshold
        return value, accepted, "rmsd>=threshold" if accepted else "rmsd<threshold"

    def _commit(self, message, image, value, accepted, reason, new_received, new_global, local) -> None:
        self.stats.keep(self.stats.decisions, Decision(message.stamp, message.source_id, value, accepted, reason))
        source = self.stats.per_source[message.source_id]
        source.considered += 1
        if not accepted:
            source.rejected += 1
            return
        source.accepted += 1
        if self.stats.first_accepted_stamp is None:
            self.stats.first_accepted_stamp = message.stamp
        self._received = new_received
        self._last_accepted = image
        # L changed while merging: G from the new R and the current L
        self._global = new_global if self._local is local else self._global_of(new_received, self._local)

    def _merge(self, a: MapImage, b: MapImage) -> MapImage:
        return merge(a, b, keep_occupied=self.config.merge == "keep_occupied")

    def _global_of(self, received: MapImage | None, local: MapImage | None) -> MapImage | None:
        """``G``: ``merge(R, L)``, or whichever of the two exists."""
        if local is None or received is None:
            return received if local is None else local
        return self._merge(received, local)
