"""YDLidar X4 over serial: the byte protocol (``protocol``) and the device (``device``)."""

from hardware.ydlidar import protocol
from hardware.ydlidar.device import RevolutionAssembler, X4Config, X4Stats, YdlidarX4
from hardware.ydlidar.protocol import *  # noqa: F403 - the protocol's names, as `hardware.ydlidar.X`

__all__ = ["RevolutionAssembler", "X4Config", "X4Stats", "YdlidarX4", *protocol.__all__]
