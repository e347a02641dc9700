"""The swarm protocol: image messages, merge, RMSD gate, agent, transports.

``ZenohTransport`` is imported on first use, so that the protocol works
without the optional ``eclipse-zenoh`` dependency.
"""

from exchange.agent import AgentConfig, SwarmAgent
from exchange.align import align, union_canvas
from exchange.codec import DEFAULT_MAX_PIXELS, decode, encode
from exchange.freshness import SequenceTracker, start_epoch
from exchange.merge import merge, rmsd
from exchange.messages import DecodeError, MapMessage, Message, PoseMessage
from exchange.signing import Ed25519Signing, HmacSigning, public_key_text
from exchange.stats import AgentStats, Decision, Ignored, SourceStats
from exchange.transport import BusEndpoint, InProcessBus, Transport

__all__ = [
    "DEFAULT_MAX_PIXELS",
    "AgentConfig",
    "AgentStats",
    "BusEndpoint",
    "Decision",
    "DecodeError",
    "Ed25519Signing",
    "HmacSigning",
    "Ignored",
    "InProcessBus",
    "MapMessage",
    "Message",
    "PoseMessage",
    "SequenceTracker",
    "SourceStats",
    "SwarmAgent",
    "Transport",
    "ZenohTransport",
    "align",
    "decode",
    "encode",
    "merge",
    "public_key_text",
    "rmsd",
    "start_epoch",
    "union_canvas",
]


def __getattr__(name: str):
    if name == "ZenohTransport":
        from exchange.zenoh_transport import ZenohTransport

        return ZenohTransport
    raise AttributeError(f"module 'exchange' has no attribute {name!r}")
