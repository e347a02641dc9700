"""`graphslam robot`'s settings: the node's sections (``slam``, ``grid``, ``protocol``, ``swarm``) and the robot's own.

``graphslam robot --config FILE`` overlays a YAML file on these defaults. The node's
sections are ``node.config.NodeConfig``'s, unchanged (their owners give the
defaults); this module adds the drivers, the camera, Zenoh, the behaviour, the
reconnection back-off and the output.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hardware.rvr import RvrConfig
from hardware.ydlidar import X4Config
from node.behaviour import BehaviourConfig
from node.config import NodeConfig


class RobotSection(BaseModel):
    model_config = ConfigDict(extra="forbid")

    id: int = Field(0, ge=0, description="this robot's id in the swarm (protocol.swarm_ids lists them all)")
    initial_pose: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="known start pose x, y, theta in the shared world frame (protocol.frames: "
        "shared); with frames: unknown the robot's frame is its start, so it must stay 0, 0, 0"
    )


class CameraSection(BaseModel):
    model_config = ConfigDict(extra="forbid")

    mode: Literal["oakd", "fake", "always", "never"] = Field(
        "oakd", description="oakd: red-LED detection and stereo depth on the OAK-D; fake: the fake camera of the fake "
        "devices at link; always: a stand-in that sees a robot every detect_interval_s, without position (tests, "
        "demos); never: no camera, the robot only receives"
    )
    link: str | None = Field(None, description="fake: the fake camera's port (python -m hardware.fakes swarm)")
    identity: Literal["sole_peer", "none"] = Field(
        "sole_peer", description="whose a sighting is (all LEDs are red): sole_peer: the only other robot of "
        "protocol.swarm_ids, else the only peer heard; none: always unidentified"
    )
    detect_interval_s: float = Field(0.5, gt=0, description="look for a robot this often (each sighting publishes G)")
    stall_timeout_s: float = Field(5.0, gt=0, description="no camera frame for this long = camera lost")
    oakd: dict[str, Any] = Field(
        default_factory=dict, description="hardware.oakd.OakdConfig: camera (size, fps, socket, depth) and detector "
        "settings (window, threshold, spatial: intrinsics, mounting, depth range)"
    )


class ReconnectConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    initial_s: float = Field(0.5, gt=0, description="first wait after a device failed")
    factor: float = Field(2.0, ge=1.0, description="each further failure multiplies the wait by this")
    max_s: float = Field(10.0, gt=0, description="longest wait between attempts")


def _robot_walk() -> BehaviourConfig:
    # The X4 sees nothing closer than 0.12 m; 0.35 m leaves room to stop an RVR (~0.2 m long, lidar centred).
    return BehaviourConfig(obstacle_threshold=0.35)


class BehaviourSection(BaseModel):
    model_config = ConfigDict(extra="forbid")

    mode: Literal["random_walk", "external", "none"] = Field(
        "random_walk", description="random_walk: the thesis' explorer; external: wheel commands from a stream; none: stand still"
    )
    walk: BehaviourConfig = Field(default_factory=_robot_walk)
    track_width: float = Field(0.18, gt=0, description="distance between the RVR's tracks (m)")
    full_scale_speed: float = Field(
        1.0, gt=0, description="wheel speed (m/s) of a normalised tank command of 1.0; calibrate on your RVR"
    )
    seed: int | None = Field(None, description="random-walk seed (None: fresh each run)")
    external_source: str = Field(
        "-", description="external: file or FIFO of 'LEFT RIGHT' lines, normalised -1..1 ('-' = stdin)"
    )
    external_timeout_s: float = Field(0.5, gt=0, description="external: stop when no command came for this long")


class ZenohSection(BaseModel):
    model_config = ConfigDict(extra="forbid")

    endpoints: list[str] = Field(default_factory=list, description="locators to connect to, e.g. tcp/192.168.1.11:7447")
    listen: list[str] | None = Field(None, description="locators to listen on (None: Zenoh's default)")
    multicast_scouting: bool = Field(True, description="find peers on the local network without endpoints")


class OutputSection(BaseModel):
    model_config = ConfigDict(extra="forbid")

    directory: Path = Field(Path("out/robot"), description="maps, trajectory and statistics are written here")
    save_interval_s: float = Field(10.0, gt=0, description="write everything this often (and on stop)")
    status_interval_s: float = Field(5.0, gt=0, description="status line period when stderr is not a terminal")


class RobotConfig(NodeConfig):
    """Everything one robot needs: the node's sections, unchanged and top-level, and the robot's own."""

    robot: RobotSection = Field(default_factory=RobotSection)
    lidar: X4Config = Field(default_factory=X4Config)
    rvr: RvrConfig = Field(default_factory=RvrConfig)
    camera: CameraSection = Field(default_factory=CameraSection)
    zenoh: ZenohSection = Field(default_factory=ZenohSection)
    behaviour: BehaviourSection = Field(default_factory=BehaviourSection)
    reconnect: ReconnectConfig = Field(default_factory=ReconnectConfig)
    output: OutputSection = Field(default_factory=OutputSection)

    @model_validator(mode="after")
    def _own_id_in_swarm(self) -> RobotConfig:
        ids = self.protocol.swarm_ids
        if ids is not None and self.robot.id not in ids:
            raise ValueError(f"robot.id {self.robot.id} is not in protocol.swarm_ids {ids}")
        self.protocol.signing(self.robot.id)  # Ed25519: this robot's private key must be the one listed for it
        if self.protocol.frames == "unknown" and any(self.robot.initial_pose):
            raise ValueError("robot.initial_pose must be 0, 0, 0 with protocol.frames: unknown (each robot's world "
                             "frame is its own start pose)")
        if self.camera.mode == "fake" and not self.camera.link:
            raise ValueError("camera.link: the fake camera's port is needed with camera.mode: fake")
        if self.camera.mode == "oakd" and self.camera.oakd:  # depthai is imported only to check real settings
            from hardware.oakd import OakdConfig

            try:
                OakdConfig.model_validate(self.camera.oakd)
            except ValidationError as exc:
                first = exc.errors()[0]
                raise ValueError(f"camera.oakd.{'.'.join(map(str, first['loc']))}: {first['msg']}") from None
        return self
