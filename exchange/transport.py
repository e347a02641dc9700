"""How encoded messages travel: the transport interface and the in-process bus.

Transports carry *encoded bytes*: the agent encodes what it sends and decodes
what it receives, so the wire codec (signature, size limits, replay detection)
runs on every hop, in the simulator exactly as between real robots. A
transport broadcasts to every other robot of its swarm, never back to itself.
"""

from __future__ import annotations

import heapq
import itertools
import random
from collections.abc import Callable
from typing import Literal, Protocol

#: ``handler(data)``, or ``handler(data, sender)`` where the transport knows who sent it (the robot id
#: chunk of a Zenoh key expression); the in-process bus, a trusted medium, passes no sender.
BytesHandler = Callable[..., None]
Kind = Literal["map", "pose"]


class Transport(Protocol):
    """One robot's connection to its swarm."""

    def publish_map(self, data: bytes, stamp: float) -> None:
        """Broadcast an encoded map message sent at ``stamp``."""

    def publish_pose(self, data: bytes, stamp: float) -> None:
        """Broadcast an encoded pose message sent at ``stamp``."""

    def subscribe(self, on_map: BytesHandler, on_pose: BytesHandler) -> None:
        """Call ``on_map`` / ``on_pose`` with every encoded message from the other robots."""

    def close(self) -> None:
        """Stop sending and receiving."""


#: a queued message: (due, publish order, receiver, kind, data); tuples order by due, then publish order
_Delivery = tuple[float, int, int, Kind, bytes]


class InProcessBus:
    """A broadcast medium between the agents of one process (simulator, log replay).

    Delivery is explicit and deterministic: ``deliver_due(now)`` hands over, in
    publish order, every queued message whose ``stamp + latency <= now``. Each
    receiver loses a message with ``drop_probability``, drawn from a generator
    seeded with ``seed``.
    """

    def __init__(self, drop_probability: float = 0.0, latency: float = 0.0, seed: int = 0) -> None:
        if not 0.0 <= drop_probability <= 1.0:
            raise ValueError(f"drop_probability must be in [0, 1], got {drop_probability}")
        if latency < 0.0:
            raise ValueError(f"latency must be >= 0, got {latency}")
        self.drop_probability = drop_probability
        self.latency = latency
        self._rng = random.Random(seed)
        self._endpoints: dict[int, BusEndpoint] = {}
        self._queue: list[_Delivery] = []
        self._order = itertools.count()
        self.published = 0
        self.dropped = 0
        self.delivered = 0

    def endpoint(self, robot_id: int) -> BusEndpoint:
        """The transport for ``robot_id`` (one per robot)."""
        if robot_id in self._endpoints:
            raise ValueError(f"robot {robot_id} already has an endpoint on this bus")
        endpoint = BusEndpoint(self, robot_id)
        self._endpoints[robot_id] = endpoint
        return endpoint

    @property
    def pending(self) -> int:
        """Messages queued and not yet delivered."""
        return len(self._queue)

    def deliver_due(self, now: float) -> int:
        """Deliver every queued message due at ``now``; return how many were delivered."""
        count = 0
        queue = self._queue
        while queue and queue[0][0] <= now:
            _, _, receiver, kind, data = heapq.heappop(queue)
            endpoint = self._endpoints.get(receiver)
            if endpoint is not None:
                endpoint.deliver(kind, data)
                count += 1
        self.delivered += count
        return count

    def _publish(self, sender: int, kind: Kind, data: bytes, stamp: float) -> None:
        self.published += 1
        for receiver in self._endpoints:
            if receiver == sender:
                continue
            if self.drop_probability and self._rng.random() < self.drop_probability:
                self.dropped += 1
                continue
            heapq.heappush(self._queue, (stamp + self.latency, next(self._order), receiver, kind, data))

    def _detach(self, robot_id: int) -> None:
        self._endpoints.pop(robot_id, None)
        self._queue = [d for d in self._queue if d[2] != robot_id]
        heapq.heapify(self._queue)


class BusEndpoint:
    """One robot's ``Transport`` on an ``InProcessBus``."""

    def __init__(self, bus: InProcessBus, robot_id: int) -> None:
        self._bus = bus
        self.robot_id = robot_id
        self._handlers: list[tuple[BytesHandler, BytesHandler]] = []
        self._closed = False

    def publish_map(self, data: bytes, stamp: float) -> None:
        if not self._closed:
            self._bus._publish(self.robot_id, "map", data, stamp)

    def publish_pose(self, data: bytes, stamp: float) -> None:
        if not self._closed:
            self._bus._publish(self.robot_id, "pose", data, stamp)

    def subscribe(self, on_map: BytesHandler, on_pose: BytesHandler) -> None:
        self._handlers.append((on_map, on_pose))

    def deliver(self, kind: Kind, data: bytes) -> None:
        """Hand one message to this endpoint's subscribers (called by the bus)."""
        for on_map, on_pose in self._handlers:
            (on_map if kind == "map" else on_pose)(data)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._bus._detach(self.robot_id)
