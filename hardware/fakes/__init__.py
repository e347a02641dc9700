"""A fake YDLidar X4 and a fake Sphero RVR speaking the real byte protocols on pseudo-terminals.

The drivers open them like serial ports, so tests (and end-to-end runs of the robot
runtime) exercise the real code path without hardware. Faults can be injected:
garbage between packets, corrupted checksums, packets split over many writes, a
device unplugged and plugged back (the symlink path survives, like a udev name),
an RVR that falls asleep.

Command line (prints one ``NAME PATH`` line per device, runs until Ctrl-C/SIGTERM)::

    python -m hardware.fakes x4 --link /tmp/x4
    python -m hardware.fakes rvr --link /tmp/rvr
    python -m hardware.fakes robot --x4-link /tmp/x4 --rvr-link /tmp/rvr --pose 0,0,0
    python -m hardware.fakes swarm --dir /tmp/fakes --pose -2,-1,0 --pose 2,1,3.14

``robot`` runs both and puts the lidar on the moving RVR, so what it sees follows the
drive commands. ``swarm`` runs one such robot per ``--pose`` in one world, each with a
fake camera that sees the others (``camera.mode: fake``, ``hardware.camera_link``).
The world is a 6 x 4 m room with a box, in world coordinates (REP-103).

Modules: ``link`` (the pseudo-terminal, the device thread, fault injection),
``world`` (walls and ray casting), ``x4``, ``rvr``, ``robot`` (the two together),
``camera``, ``swarm`` (robots and cameras in one world) and ``__main__`` (the
command line). Robots never import this package.
"""

from hardware.fakes.camera import FakeCamera, FakeCameraConfig
from hardware.fakes.link import FakeSerialDevice, FaultConfig, PtyLink
from hardware.fakes.robot import FakeRobot
from hardware.fakes.rvr import FakeRvr, FakeRvrConfig
from hardware.fakes.swarm import FakeSwarm
from hardware.fakes.world import SegmentWorld
from hardware.fakes.x4 import FakeX4, FakeX4Config

__all__ = [
    "FakeCamera",
    "FakeCameraConfig",
    "FakeRobot",
    "FakeRvr",
    "FakeRvrConfig",
    "FakeSerialDevice",
    "FakeSwarm",
    "FakeX4",
    "FakeX4Config",
    "FaultConfig",
    "PtyLink",
    "SegmentWorld",
]
