"""What an agent did with the messages it got: counts per source, and its recent decisions."""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass, field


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


@dataclass(frozen=True)
class Ignored:
    """A map message received but not considered: its send ``stamp``, ``source`` and the rule that dropped it."""

    stamp: float
    source: int
    reason: str


@dataclass(frozen=True)
class FrameConfirmation:
    """A peer's frame confirmed (``frames: unknown``): the peer's start pose in this robot's frame from ``stamp`` on."""

    stamp: float
    source: int
    x: float
    y: float
    theta: float


@dataclass
class AgentStats:
    """What the agent did with the messages it got (the numbers behind the thesis' Tables 4.1 and 5.1).

    Counts cover every message; ``decisions`` and ``ignored_messages`` keep the
    last ``history`` entries, so that no sender can grow them without bound.
    """

    per_source: dict[int, SourceStats] = field(default_factory=dict)
    ignored: Counter[str] = field(default_factory=Counter)
    decode_errors: Counter[str] = field(default_factory=Counter)
    decisions: list[Decision] = field(default_factory=list)
    ignored_messages: list[Ignored] = field(default_factory=list)
    frame_confirmations: list[FrameConfirmation] = field(default_factory=list)
    first_accepted_stamp: float | None = None
    maps_sent: int = 0
    poses_received: int = 0
    sightings: int = 0  # other robots seen by the camera (the frame alignment's input)
    history: int = 100

    def source(self, source_id: int) -> SourceStats:
        return self.per_source.setdefault(source_id, SourceStats())

    def keep(self, entries: list, entry: Decision | Ignored | FrameConfirmation) -> None:
        """Append to ``decisions``, ``ignored_messages`` or ``frame_confirmations``, dropping all but the last ``history``."""
        entries.append(entry)
        if len(entries) > self.history:
            del entries[: len(entries) - self.history]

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
            "sightings": self.sightings,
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
            "ignored_messages": [asdict(i) for i in self.ignored_messages],
            "frame_confirmations": [asdict(c) for c in self.frame_confirmations],
        }
