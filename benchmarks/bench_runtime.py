"""CPU per scan of the whole `graphslam robot` loop at 10 Hz X4 scans (target: under 25 % of one core).

    python benchmarks/bench_runtime.py [--seconds 40] [--no-peer]

The measured robot runs in this process on fake devices (a fake RVR carrying a fake X4,
in a separate process on ptys, so the fakes' own cost is not counted): driver threads,
online SLAM, local map every 2 s, pose on every scan, its global map sent every 0.5 s
(camera stand-in), Zenoh. A peer robot (its own fakes, its own `graphslam robot`
process) sends its maps too, so receiving, gating and merging are in the figure.
Printed: scans, process CPU per scan and as a share of one core at 10 Hz.
"""

from __future__ import annotations

import argparse
import io
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

from common.settings import load_config
from hardware.robot_config import RobotConfig
from hardware.runtime import RobotRuntime

ROOT = Path(__file__).resolve().parents[1]
WARMUP_S = 3.0  # device set-up and the first keyframes are not the steady state


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _config(tmp: Path, robot_id: int, pose: str, ports: list[int]) -> dict:
    x, y, theta = (float(v) for v in pose.split(","))
    return {
        "robot": {"id": robot_id, "initial_pose": [x, y, theta]},
        "lidar": {"port": str(tmp / f"x4-{robot_id}"), "motor_spinup_s": 0.0},
        "rvr": {"port": str(tmp / f"rvr-{robot_id}"), "wake_delay_s": 0.1},
        "camera": {"mode": "always", "detect_interval_s": 0.5},
        "grid": {"max_usable_range": 0.4},  # the thesis' maxUrange, as on the robots
        "protocol": {"swarm_id": "bench", "max_distance": 20.0},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{ports[robot_id]}"],
                  "endpoints": [f"tcp/127.0.0.1:{ports[1 - robot_id]}"], "multicast_scouting": False},
        "behaviour": {"seed": robot_id},
        "output": {"directory": str(tmp / f"out{robot_id}")},
    }


def _fake_robot(tmp: Path, robot_id: int, pose: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-m", "hardware.fakes", "robot", "--x4-link", str(tmp / f"x4-{robot_id}"),
         "--rvr-link", str(tmp / f"rvr-{robot_id}"), f"--pose={pose}"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )
    proc.stdout.readline(), proc.stdout.readline()  # both devices are up
    return proc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=40.0, help="measured run time")
    ap.add_argument("--no-peer", action="store_true", help="no second robot (no maps to receive)")
    args = ap.parse_args()
    poses = ["2.0,-1.2,0.0", "-2.0,1.2,3.14159"]
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        ports = [_free_port(), _free_port()]
        procs = [_fake_robot(tmp, 0, poses[0])]
        try:
            if not args.no_peer:
                procs.append(_fake_robot(tmp, 1, poses[1]))
                peer_cfg = tmp / "peer.yaml"
                peer_cfg.write_text(yaml.safe_dump(_config(tmp, 1, poses[1], ports)))
                procs.append(subprocess.Popen(
                    [sys.executable, "-c", "from cli.app import app; app()", "robot", "--config", str(peer_cfg)],
                    cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                ))
            own = tmp / "robot.yaml"
            own.write_text(yaml.safe_dump(_config(tmp, 0, poses[0], ports)))
            runtime = RobotRuntime(load_config(RobotConfig, own))
            marks: dict[str, tuple[float, float, int]] = {}

            def measure() -> None:  # between two points of the real loop, past the devices' set-up
                time.sleep(WARMUP_S)
                marks["start"] = (time.monotonic(), time.process_time(), runtime.counts["scans"])
                time.sleep(args.seconds)
                marks["end"] = (time.monotonic(), time.process_time(), runtime.counts["scans"])
                runtime.stop_event.set()

            threading.Thread(target=measure, daemon=True).start()
            stats = runtime.run(status_stream=io.StringIO())
        finally:
            for proc in reversed(procs):
                proc.terminate()
                proc.wait(timeout=10)
    (w0, c0, n0), (w1, c1, n1) = marks["start"], marks["end"]
    scans, cpu, wall = n1 - n0, c1 - c0, w1 - w0
    agent = stats["agent"]
    print(f"runtime loop: {scans} scans in {wall:.1f} s ({scans / wall:.1f} Hz), process CPU {cpu:.2f} s "
          f"-> {cpu / scans * 1e3:.1f} ms/scan = {cpu / wall:.1%} of one core "
          f"({cpu / scans * 10:.1%} at 10 Hz; target < 25 %)")
    print(f"  keyframes {stats['slam']['keyframes']}, maps sent {agent['maps_sent']}, received {agent['received']}, "
          f"accepted {agent['accepted']}, rejected {agent['rejected']}")


if __name__ == "__main__":
    main()
