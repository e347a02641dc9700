"""One robot's side of the swarm protocol: the four maps and the receive rules.

State (thesis section 2.3): local map ``L`` (own scans), last accepted message
``A``, global received map ``R``, global map ``G``. The rules are docs/architecture.md's
"The swarm protocol"; the agent only reacts to what it is told (its own pose,
its local map, "I see a robot now") and to what arrives on its transport.

Gate reference: after the first acceptance ``R`` and ``A`` are the same image,
so "compare with ``A`` while one message is accepted, with ``R`` from then on"
is exactly "compare with ``R``" (``gate_reference="received"``, thesis ch. 3);
``"last_accepted"`` always compares with ``A`` (thesis ch. 2).
"""

from __future__ import annotations

import math
import secrets
import threading
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from exchange.codec import (
    DEFAULT_MAX_PIXELS,
    DecodeError,
    SequenceTracker,
    decode,
    encode,
)
from exchange.merge import merge, rmsd
from exchange.messages import MapMessage, PoseMessage
from exchange.transport import Transport
from occupancy import MapImage

#: Why a received map message was not considered (keys of ``AgentStats.ignored``).
IGNORE_REASONS = ("own_id", "unknown_id", "no_pose", "too_far", "decode_error")


class AgentConfig(BaseModel):
    """Protocol settings of one robot (thesis defaults)."""

    model_config = ConfigDict(extra="forbid")

    threshold: float = Field(8.0, ge=0.0, description="accept a message iff its RMSD to the reference is >= this (grey levels)")
    max_distance: float = Field(1.0, gt=0.0, description="ignore messages from robots farther than this (m)")
    gate_reference: Literal["received", "last_accepted"] = "received"
    swarm_ids: list[int] | None = Field(None, description="robot ids of the swarm; None accepts any id")
    map_update_interval: float = Field(2.0, gt=0.0, description="seconds between local-map re-rasterisations")
    swarm_id: str = Field("swarm", min_length=1, description="swarm name, in the key expressions and the header")
    key: str | None = Field(None, description="HMAC-SHA256 swarm key; None sends and accepts unsigned messages")
    max_pixels: int = Field(DEFAULT_MAX_PIXELS, gt=0, description="largest map image the decoder accepts")
    merge: Literal["thesis", "keep_occupied"] = Field(
        "thesis", description="keep_occupied: walls seen by one map only survive the merge (beyond the thesis)"
    )

    @field_validator("swarm_id")
    @classmethod
    def _fits_header(cls, value: str) -> str:
        if len(value.encode("utf-8")) > 255 or "/" in value or "*" in value:
            raise ValueError("swarm_id must be at most 255 UTF-8 bytes without '/' or '*'")
        return value


@dataclass
class SourceStats:
    """Counts for the map messages from one source."""

    received: int = 0
    considered: int = 0
    accepted: int = 0
    rejected: int = 0
    ignored: Counter[str] = field(default_factory=Counter)


@dataclass(frozen=True)
class Decision:
    """One gate decision. ``stamp`` is the message's send time; ``rmsd`` is None for the first message."""

    stamp: float
    source: int
    rmsd: float | None
    accepted: bool
    reason: str


@dataclass
class AgentStats:
    """What the agent did with the messages it got (the numbers behind the thesis' Tables 4.1 and 5.1)."""

    per_source: dict[int, SourceStats] = field(default_factory=dict)
    ignored: Counter[str] = field(default_factory=Counter)
    decode_errors: Counter[str] = field(default_factory=Counter)
    decisions: list[Decision] = field(default_factory=list)
    first_accepted_stamp: float | None = None
    maps_sent: int = 0
    poses_received: int = 0

    def source(self, source_id: int) -> SourceStats:
        return self.per_source.setdefault(source_id, SourceStats())

    @property
    def received(self) -> int:
        return sum(s.received for s in self.per_source.values())

    @property
    def considered(self) -> int:
        return sum(s.considered for s in self.per_source.values())

    @property
    def accepted(self) -> int:
        return sum(s.accepted for s in self.per_source.values())

    @property
    def rejected(self) -> int:
        return sum(s.rejected for s in self.per_source.values())

    def to_dict(self) -> dict:
        """A JSON-serialisable summary (source ids become string keys)."""
        return {
            "received": self.received,
            "considered": self.considered,
            "accepted": self.accepted,
            "rejected": self.rejected,
            "ignored": dict(self.ignored),
            "decode_errors": dict(self.decode_errors),
            "first_accepted_stamp": self.first_accepted_stamp,
            "maps_sent": self.maps_sent,
            "poses_received": self.poses_received,
            "per_source": {
                str(source): {
                    "received": s.received,
                    "considered": s.considered,
                    "accepted": s.accepted,
                    "rejected": s.rejected,
                    "ignored": dict(s.ignored),
                }
                for source, s in sorted(self.per_source.items())
            },
            "decisions": [asdict(d) for d in self.decisions],
        }


@dataclass(frozen=True)
class _Position:
    x: float
    y: float


class SwarmAgent:
    """The protocol state machine of robot ``robot_id``, talking through ``transport``.

    Thread-safe: transports may call back from their own threads. Messages are
    encoded and published under the lock, so they leave in sequence order.
    """

    def __init__(self, robot_id: int, config: AgentConfig, transport: Transport) -> None:
        self.robot_id = robot_id
        self.config = config
        self.stats = AgentStats()
        self._transport = transport
        self._lock = threading.RLock()
        self._tracker = SequenceTracker()
        self._session = secrets.randbits(64)
        self._map_seq = 0
        self._pose_seq = 0
        self._local: MapImage | None = None
        self._local_stamp: float | None = None
        self._last_accepted: MapImage | None = None
        self._received: MapImage | None = None
        self._global: MapImage | None = None
        self._own_position: _Position | None = None
        self._peer_positions: dict[int, _Position] = {}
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
        """Record the robot's own pose estimate and share it on the pose topic."""
        with self._lock:
            self._own_position = _Position(x, y)
            message = PoseMessage(self.robot_id, self._pose_seq, stamp, x, y, theta, self.config.swarm_id, self._session)
            self._pose_seq += 1
            self._transport.publish_pose(encode(message, self.config.key), stamp)

    def local_map_due(self, stamp: float) -> bool:
        """Whether ``map_update_interval`` has passed since the last ``set_local_map``."""
        return self._local_stamp is None or stamp - self._local_stamp >= self.config.map_update_interval

    def set_local_map(self, stamp: float, local_map: MapImage | None) -> None:
        """Replace ``L`` (None: the robot's SLAM is down) and rebuild ``G``."""
        with self._lock:
            self._local = local_map
            self._local_stamp = stamp
            self._rebuild_global()

    def perceive(self, stamp: float) -> bool:
        """The robot sees another robot: publish ``G``. Returns whether a map was sent."""
        with self._lock:
            if self._global is None:
                return False
            message = MapMessage(self.robot_id, self._map_seq, stamp, self._global, self.config.swarm_id, self._session)
            self._map_seq += 1
            self.stats.maps_sent += 1
            self._transport.publish_map(encode(message, self.config.key), stamp)  # in seq order
        return True

    @property
    def peers(self) -> list[int]:
        """Robots whose pose this agent has heard."""
        with self._lock:
            return sorted(self._peer_positions)

    def stats_snapshot(self) -> dict:
        """``stats.to_dict()`` taken under the agent's lock (transports update stats from their threads)."""
        with self._lock:
            return self.stats.to_dict()

    def close(self) -> None:
        """Close the transport; the agent's maps and statistics stay readable."""
        self._transport.close()

    # --- what arrives -----------------------------------------------------
    def _decode(self, data: bytes, expected: type[MapMessage] | type[PoseMessage]) -> MapMessage | PoseMessage | None:
        try:
            message = decode(
                data,
                key=self.config.key,
                max_pixels=self.config.max_pixels,
                swarm_id=self.config.swarm_id,
                tracker=self._tracker,
            )
        except DecodeError as exc:
            self.stats.decode_errors[exc.reason] += 1
            return None
        if not isinstance(message, expected):
            self.stats.decode_errors["wrong_topic"] += 1
            return None
        return message

    def _on_pose_bytes(self, data: bytes) -> None:
        with self._lock:
            message = self._decode(data, PoseMessage)
            if message is None or self._ignore_reason_for_id(message.source_id):
                return
            self.stats.poses_received += 1
            self._peer_positions[message.source_id] = _Position(message.x, message.y)

    def _on_map_bytes(self, data: bytes) -> None:
        with self._lock:
            message = self._decode(data, MapMessage)
            if message is None:
                self.stats.ignored["decode_error"] += 1
                return
            source = self.stats.source(message.source_id)
            source.received += 1
            reason = self._ignore_reason_for_id(message.source_id) or self._ignore_reason_for_distance(message.source_id)
            if reason:
                source.ignored[reason] += 1
                self.stats.ignored[reason] += 1
                return
            source.considered += 1
            self._gate(message, source)

    def _ignore_reason_for_id(self, source_id: int) -> str | None:
        if source_id == self.robot_id:
            return "own_id"
        if self.config.swarm_ids is not None and source_id not in self.config.swarm_ids:
            return "unknown_id"
        return None

    def _ignore_reason_for_distance(self, source_id: int) -> str | None:
        peer = self._peer_positions.get(source_id)
        if peer is None or self._own_position is None:
            return "no_pose"
        if math.hypot(peer.x - self._own_position.x, peer.y - self._own_position.y) > self.config.max_distance:
            return "too_far"
        return None

    def _gate(self, message: MapMessage, source: SourceStats) -> None:
        if self._received is None:
            value, accepted, reason = None, True, "first_message"
        else:
            reference = self._received if self.config.gate_reference == "received" else self._last_accepted
            value = rmsd(message.image, reference)
            accepted = value >= self.config.threshold
            reason = "rmsd>=threshold" if accepted else "rmsd<threshold"
        self.stats.decisions.append(Decision(message.stamp, message.source_id, value, accepted, reason))
        if not accepted:
            source.rejected += 1
            return
        source.accepted += 1
        if self.stats.first_accepted_stamp is None:
            self.stats.first_accepted_stamp = message.stamp
        self._received = message.image if self._received is None else self._merge(self._received, message.image)
        self._last_accepted = message.image
        self._rebuild_global()

    def _merge(self, a: MapImage, b: MapImage) -> MapImage:
        return merge(a, b, keep_occupied=self.config.merge == "keep_occupied")

    def _rebuild_global(self) -> None:
        if self._local is None:
            self._global = self._received
        elif self._received is None:
            self._global = self._local
        else:
            self._global = self._merge(self._received, self._local)
