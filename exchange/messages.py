"""What robots say to each other: a map image or a pose, each tagged with its sender; and why one is refused."""

from __future__ import annotations

from dataclasses import dataclass

from occupancy import MapImage


@dataclass(frozen=True, eq=False)
class MapMessage:
    """A robot's global map ``G`` as sent.

    ``session`` is the sender's epoch, which grows across its restarts;
    together with ``seq`` (counting up from 0 within the epoch) it orders a
    sender's messages, so a receiver tells a replay from a restarted sender
    (``exchange.freshness``).
    """

    source_id: int
    seq: int
    stamp: float
    image: MapImage
    swarm_id: str = "swarm"
    session: int = 0


@dataclass(frozen=True)
class PoseMessage:
    """A robot's current pose estimate in the shared world frame (metres, radians)."""

    source_id: int
    seq: int
    stamp: float
    x: float
    y: float
    theta: float
    swarm_id: str = "swarm"
    session: int = 0


Message = MapMessage | PoseMessage


class DecodeError(ValueError):
    """A message that must not be used; ``reason`` is a short machine-readable code."""

    def __init__(self, reason: str, detail: str = "", source_id: int | None = None, stamp: float | None = None) -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail
        self.source_id = source_id  # set when a known sender was refused (not for garbage)
        self.stamp = stamp
