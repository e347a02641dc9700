"""The one loop that drives the nodes of an in-process swarm (the simulator and the log replay).

A world hands over *ticks*: a stamp, the inputs that arrived for each robot by
then, and a way to ask, once those are fed, which robots perceive another one.
Per tick every input goes to its node, the bus delivers what is due, and every
perceiving robot publishes its global map.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from common.types import Odometry, Pose2, Scan, Sighting
from exchange import InProcessBus
from node.swarm_node import SwarmNode


@dataclass(frozen=True)
class Tick:
    stamp: float
    inputs: Sequence[tuple[int, Odometry | Scan | Sighting]]  # (robot id, item), in feeding order
    perceiving: Callable[[], Iterable[int]]  # robots that see another robot, asked after the inputs are fed


#: called for every scan that reached a node's pose source, with the pose it gave
OnPose = Callable[[int, Scan, Pose2], None]


def drive(nodes: Sequence[SwarmNode], bus: InProcessBus, ticks: Iterable[Tick], on_pose: OnPose | None = None) -> None:
    """Feed every tick to ``nodes``; returns when ``ticks`` is exhausted."""
    for tick in ticks:
        for rid, item in tick.inputs:
            node = nodes[rid]
            if isinstance(item, Odometry):
                node.add_odometry(item)
                continue
            if isinstance(item, Sighting):
                node.sight(item)
                continue
            pose = node.add_scan(item)
            if pose is not None and on_pose is not None:
                on_pose(rid, item, pose)
        bus.deliver_due(tick.stamp)
        for rid in tick.perceiving():
            nodes[rid].perceive(tick.stamp)
