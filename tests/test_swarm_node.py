import numpy as np

from common.types import Odometry, Pose2, Scan
from exchange import InProcessBus
from node.config import NodeConfig, SwarmSection
from node.swarm_node import SwarmNode
from occupancy import FREE
from occupancy.grid import GridConfig
from tests.synthetic import loop_path, stream


def test_mapping_node_shares_its_map_with_a_node_whose_slam_is_down():
    bus = InProcessBus()
    config = NodeConfig(grid=GridConfig(max_usable_range=3.0))
    truth = loop_path(steps=60)
    mapper = SwarmNode(0, config, bus.endpoint(0), truth[0])
    # the relay waits where the mapper will end up
    down = config.model_copy(update={"swarm": SwarmSection(pose_source="off")})
    relay = SwarmNode(1, down, bus.endpoint(1), truth[29].compose(Pose2(0.3, 0.0, 0.0)))
    for item in stream(truth[:30], truth[:30]):
        if isinstance(item, Odometry):
            mapper.add_odometry(item)
            relay.add_odometry(Odometry(item.stamp, Pose2(0.0, 0.0, 0.0)))  # standing still
        else:
            mapper.add_scan(item)
            relay.add_scan(item)  # without SLAM the scan only shares the odometry pose
            bus.deliver_due(item.stamp)
    assert mapper.local_map is not None and relay.local_map is None and relay.global_map is None
    # the robots are within max_distance; the mapper sees the relay and publishes G
    mapper.add_scan(Scan(200.0, np.array([1.0]), 0.0, 0.1, 0.1, 30.0))
    relay.add_scan(Scan(200.0, np.array([1.0]), 0.0, 0.1, 0.1, 30.0))
    bus.deliver_due(200.0)
    assert mapper.perceive(200.0)
    bus.deliver_due(200.0)
    assert relay.protocol_stats()["accepted"] == 1
    assert relay.global_map is not None
    assert relay.global_map.value_at(truth[0].x, truth[0].y) == FREE


def test_publish_interval_limits_map_messages():
    bus = InProcessBus()
    node = SwarmNode(0, NodeConfig(swarm=SwarmSection(publish_interval=1.0)), bus.endpoint(0), Pose2(0, 0, 0))
    truth = loop_path(steps=20)
    for item in stream(truth, truth):
        (node.add_scan if isinstance(item, Scan) else node.add_odometry)(item)
    stamp = 100.0 + 20 * 0.2
    assert node.perceive(stamp)
    assert not node.perceive(stamp + 0.5)
    assert node.perceive(stamp + 1.0)
