"""The swarm transport between real robots: Zenoh in peer mode.

Robot ``r`` of swarm ``s`` publishes on ``graphslam/<s>/<r>/map`` and
``graphslam/<s>/<r>/pose`` and subscribes to ``graphslam/<s>/*/map`` and
``graphslam/<s>/*/pose``. Payloads are the codec's bytes; the subscriber only
accepts samples from other sessions (``Locality.REMOTE``), so a robot never
hears itself. Handlers get the key expression's robot chunk as ``sender``,
which the codec binds to the header's source id.
"""

from __future__ import annotations

import json
import logging

import zenoh

from exchange.transport import BytesHandler

log = logging.getLogger(__name__)


def key_expression(swarm_id: str, robot: int | str, kind: str) -> str:
    """``graphslam/<swarm>/<robot>/<kind>``; ``robot="*"`` gives the subscription pattern."""
    return f"graphslam/{swarm_id}/{robot}/{kind}"


class ZenohTransport:
    """A ``Transport`` over a Zenoh peer session.

    ``endpoints`` are locators to connect to (``tcp/192.168.1.10:7447``),
    ``listen`` the locators to accept connections on (``None`` keeps Zenoh's
    default, ``[]`` listens nowhere). With multicast scouting on, peers of the
    local network find each other without any endpoint configured.
    ``config_overrides`` maps further Zenoh config paths to JSON values.
    """

    def __init__(
        self,
        robot_id: int,
        swarm_id: str = "swarm",
        endpoints: list[str] | None = None,
        listen: list[str] | None = None,
        multicast_scouting: bool = True,
        config_overrides: dict[str, object] | None = None,
    ) -> None:
        if "/" in swarm_id or "*" in swarm_id or not swarm_id:
            raise ValueError(f"swarm id {swarm_id!r} is not a single key-expression chunk")
        self.robot_id = robot_id
        self.swarm_id = swarm_id
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps("peer"))
        config.insert_json5("connect/endpoints", json.dumps(list(endpoints or [])))
        if listen is not None:
            config.insert_json5("listen/endpoints", json.dumps(list(listen)))
        config.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
        for path, value in (config_overrides or {}).items():
            config.insert_json5(path, json.dumps(value))
        self._session = zenoh.open(config)
        self._map_publisher = self._session.declare_publisher(key_expression(swarm_id, robot_id, "map"))
        self._pose_publisher = self._session.declare_publisher(key_expression(swarm_id, robot_id, "pose"))
        self._subscribers: list[zenoh.Subscriber] = []

    def publish_map(self, data: bytes, stamp: float) -> None:
        if not self._session.is_closed():
            self._map_publisher.put(data)

    def publish_pose(self, data: bytes, stamp: float) -> None:
        if not self._session.is_closed():
            self._pose_publisher.put(data)

    def subscribe(self, on_map: BytesHandler, on_pose: BytesHandler) -> None:
        for kind, handler in (("map", on_map), ("pose", on_pose)):
            self._subscribers.append(
                self._session.declare_subscriber(
                    key_expression(self.swarm_id, "*", kind),
                    _sample_handler(handler),
                    allowed_origin=zenoh.Locality.REMOTE,
                )
            )

    def close(self) -> None:
        if not self._session.is_closed():
            self._session.close()


def _sample_handler(handler: BytesHandler):
    """Adapt a bytes handler to a Zenoh sample callback; never let it raise into Zenoh."""

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            chunks = str(sample.key_expr).split("/")
            handler(sample.payload.to_bytes(), chunks[2] if len(chunks) == 4 else "")
        except Exception:  # a bug downstream must not kill the subscriber thread silently
            log.exception("handler failed on %s", sample.key_expr)

    return on_sample
