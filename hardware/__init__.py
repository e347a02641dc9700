"""On-robot drivers: YDLidar X4 and Sphero RVR over serial, OAK-D robot detector."""

from hardware.detection import Detection
from hardware.rvr import (
    RvrConfig,
    RvrError,
    RvrPacket,
    RvrPacketParser,
    RvrStats,
    SpheroRvr,
)
from hardware.ydlidar import (
    RevolutionAssembler,
    ScanPacket,
    ScanPacketParser,
    X4Config,
    X4Stats,
    YdlidarError,
    YdlidarX4,
)

_OAKD = {"DetectorConfig", "OakdConfig", "OakdDetector", "OakdError", "count_red_pixels", "detect_robot"}


def __getattr__(name: str):
    # depthai is imported on first use only: it is slow to load and warns when USB is absent.
    if name in _OAKD:
        from hardware import oakd

        return getattr(oakd, name)
    raise AttributeError(f"module 'hardware' has no attribute {name!r}")


__all__ = [
    "Detection",
    "RevolutionAssembler",
    "RvrConfig",
    "RvrError",
    "RvrPacket",
    "RvrPacketParser",
    "RvrStats",
    "ScanPacket",
    "ScanPacketParser",
    "SpheroRvr",
    "X4Config",
    "X4Stats",
    "YdlidarError",
    "YdlidarX4",
    *sorted(_OAKD),
]
