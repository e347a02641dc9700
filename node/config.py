"""The settings of one robot's pipeline and of `graphslam map`, each embedding its components' sections.

Every setting has one owner: the SLAM engine owns ``slam``, the occupancy grid
``grid``, the protocol ``protocol``, the node its ``swarm`` section. Higher
configurations (a scenario, a robot's file) embed these sections unchanged;
none repeats a setting or gives it another default.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from exchange import AgentConfig
from graphslam.readers.carmen import FLASER_RANGE_MAX
from graphslam.readers.limits import MAX_CHUNK_BYTES, MAX_LINE_BYTES
from graphslam.slam import SlamConfig
from occupancy.grid import GridConfig

PoseSourceName = Literal["slam", "odometry", "off"]


class SwarmSection(BaseModel):
    """How the node runs its pipeline in the swarm."""

    model_config = ConfigDict(extra="forbid")

    pose_source: PoseSourceName = Field(
        "slam",
        description="slam: poses and local map from the graph SLAM; odometry: from raw wheel odometry (a baseline); "
        "off: SLAM down, no local map, the robot shares its odometry pose and relays what it received",
    )
    publish_interval: float = Field(
        0.0, ge=0, description="least time between two map messages of this robot [s]; 0 = every perception"
    )
    slam_every: int = Field(1, ge=1, description="feed every n-th scan to the pose source (the others are dropped)")
    map_scan_spacing: tuple[Annotated[float, Field(gt=0)], Annotated[float, Field(gt=0)]] | None = Field(
        None, description="the local map is drawn from every SLAM scan that lies this far [m, rad] from the last one "
        "drawn, keyframe or not, each moving with its keyframe's estimate, so keyframes can be sparser than the map "
        "needs scans (None: from the keyframes' scans)"
    )


class NodeConfig(BaseModel):
    """One robot's pipeline: SLAM → local map → protocol agent."""

    model_config = ConfigDict(extra="forbid")

    slam: SlamConfig = Field(default_factory=SlamConfig)
    grid: GridConfig = Field(default_factory=GridConfig)
    protocol: AgentConfig = Field(default_factory=AgentConfig)
    swarm: SwarmSection = Field(default_factory=SwarmSection)


class ReaderConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    scan_topic: str | None = Field(None, description="bags: LaserScan topic (None = the only one)")
    odom_topic: str | None = Field(None, description="bags: Odometry topic (None = the only one, else tf)")
    odom_frame: str = Field("odom", description="bags without an Odometry topic: tf parent frame of the odometry")
    base_frame: str = Field("base_link", description="bags without an Odometry topic: tf frame of the robot body")
    flaser_range_max: float = Field(FLASER_RANGE_MAX, gt=0, description="CARMEN: readings at or above are 'no return' [m]")
    max_line_bytes: int = Field(MAX_LINE_BYTES, ge=64, description="CARMEN: longer lines are skipped and counted")
    max_chunk_bytes: int = Field(
        MAX_CHUNK_BYTES, ge=1024, description="ROS 1 bags: chunks inflating past this are skipped and counted"
    )


class MapConfig(BaseModel):
    """`graphslam map`: one recorded log through the engine, rasterised."""

    model_config = ConfigDict(extra="forbid")

    initial_pose: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="known initial pose x, y, theta")
    reader: ReaderConfig = Field(default_factory=ReaderConfig)
    slam: SlamConfig = Field(default_factory=SlamConfig)
    grid: GridConfig = Field(default_factory=GridConfig)
