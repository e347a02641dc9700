"""Command line: run fake devices until Ctrl-C/SIGTERM, printing one ``NAME PATH`` line per device."""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path

import hardware.fakes
from common.types import Pose2
from hardware.fakes.link import FakeSerialDevice, FaultConfig
from hardware.fakes.robot import FakeRobot
from hardware.fakes.rvr import FakeRvr
from hardware.fakes.swarm import FakeSwarm
from hardware.fakes.x4 import FakeX4, FakeX4Config


def main(argv: list[str] | None = None) -> None:
    summary = hardware.fakes.__doc__.split("\n\n")[0]
    parser = argparse.ArgumentParser(prog="python -m hardware.fakes", description=summary)
    parser.add_argument("device", choices=["x4", "rvr", "robot", "swarm"])
    parser.add_argument("--link", help="stable symlink to the device (x4 / rvr)")
    parser.add_argument("--x4-link", help="robot: symlink for the lidar")
    parser.add_argument("--rvr-link", help="robot: symlink for the RVR")
    parser.add_argument("--pose", action="append", help="start pose X,Y,THETA in the world (swarm: one per robot)")
    parser.add_argument("--dir", help="swarm: folder for the links x4-<i>, rvr-<i>, camera-<i>")
    parser.add_argument("--hz", type=float, default=10.0, help="lidar scan frequency")
    parser.add_argument("--garbage-rate", type=float, default=0.0)
    parser.add_argument("--corrupt-rate", type=float, default=0.0)
    parser.add_argument("--split-writes", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    faults = FaultConfig(garbage_rate=args.garbage_rate, corrupt_rate=args.corrupt_rate, split_writes=args.split_writes)
    poses = [Pose2.parse(p) for p in args.pose or ["0,0,0"]]
    pose = poses[0]
    x4_config = FakeX4Config(frequency_hz=args.hz)
    devices: dict[str, FakeSerialDevice]
    if args.device == "x4":
        devices = {"x4": FakeX4(None, lambda: pose, x4_config, args.link, faults, args.seed)}
    elif args.device == "rvr":
        devices = {"rvr": FakeRvr(pose, None, args.link, faults, args.seed)}
    elif args.device == "swarm":
        devices = FakeSwarm(poses, Path(args.dir or "."), None, None, x4_config, faults, args.seed).devices()
    else:
        robot = FakeRobot(pose, None, 0.0, x4_config, args.x4_link, args.rvr_link, faults, args.seed)
        devices = {"x4": robot.x4, "rvr": robot.rvr}
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    for name, device in devices.items():
        device.start()
        print(name, device.path, flush=True)
    stop.wait()
    for device in devices.values():
        device.stop()


if __name__ == "__main__":
    main()
