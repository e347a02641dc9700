"""Robots under test: settings for fake or missing devices, `graphslam robot` processes, their summary.json,
and small file systems to fill up or make read-only."""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from common.settings import deep_merge
from common.types import Pose2
from hardware.robot_config import RobotConfig

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def robot_config(folder: Path, robot_id: int, pose: Pose2, ports: list[int], overlay: dict | None = None) -> Path:
    """Robot ``robot_id`` of a two-robot swarm on the fake devices at ``folder``/x4-<id>, rvr-<id>; ``overlay``
    is deep-merged over it. Writes ``folder``/robot<id>.yaml and returns its path."""
    peer = 1 - robot_id
    config = {
        "robot": {"id": robot_id, "initial_pose": [pose.x, pose.y, pose.theta]},
        "lidar": {"port": str(folder / f"x4-{robot_id}"), "motor_spinup_s": 0.0},
        "rvr": {"port": str(folder / f"rvr-{robot_id}"), "wake_delay_s": 0.1},
        "camera": {"mode": "always", "detect_interval_s": 1.0},
        "grid": {"max_usable_range": 0.4},  # the thesis' maxUrange
        # the fake robots drive in two copies of one room and never meet: let every map through the distance rule
        "protocol": {"swarm_id": "e2e", "swarm_ids": [0, 1], "max_distance": 20.0},
        "zenoh": {
            "listen": [f"tcp/127.0.0.1:{ports[robot_id]}"],
            "endpoints": [f"tcp/127.0.0.1:{ports[peer]}"],
            "multicast_scouting": False,
        },
        "behaviour": {"seed": robot_id},
        "reconnect": {"initial_s": 0.25, "max_s": 1.0},
        "output": {"directory": str(folder / f"out{robot_id}"), "save_interval_s": 1.0},
    }
    path = folder / f"robot{robot_id}.yaml"
    path.write_text(yaml.safe_dump(deep_merge(config, overlay or {})))
    return path


def deviceless_config(folder: Path, **sections) -> RobotConfig:
    """A robot whose lidar and RVR ports do not exist; ``sections`` replace whole top-level sections."""
    return RobotConfig.model_validate({
        "robot": {"id": 0, "initial_pose": [0.5, 0.5, 0.0]},
        "lidar": {"port": str(folder / "no-x4")},
        "rvr": {"port": str(folder / "no-rvr")},
        "protocol": {"swarm_ids": [0, 1], "map_update_interval": 0.01},
        "reconnect": {"initial_s": 0.05, "max_s": 0.2},
        "output": {"directory": str(folder / "out")},
        **sections,
    })


def graphslam(log: Path, *args: str, prelude: str = "") -> subprocess.Popen:
    """`graphslam ARGS` in a subprocess, after the Python statements ``prelude``; stdout to ``log``.out, stderr to
    ``log``.err (a pipe could fill up)."""
    code = f"{prelude}\nfrom cli.app import app; app()"
    with open(log.with_suffix(".out"), "w") as out, open(log.with_suffix(".err"), "w") as err:
        return subprocess.Popen([sys.executable, "-c", code, *args], cwd=ROOT, stdout=out, stderr=err)


def fake_robot(folder: Path, robot_id: int, pose: Pose2) -> subprocess.Popen:
    """`python -m hardware.fakes robot` with its devices at ``folder``/x4-<id> and rvr-<id>, once they are up."""
    args = ["--x4-link", str(folder / f"x4-{robot_id}"), "--rvr-link", str(folder / f"rvr-{robot_id}"),
            f"--pose={pose.x},{pose.y},{pose.theta}", "--seed", str(10 * robot_id)]
    proc = subprocess.Popen([sys.executable, "-m", "hardware.fakes", "robot", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert [proc.stdout.readline().split()[0] for _ in range(2)] == ["x4", "rvr"]
    return proc


def fault_prelude(trigger: Path) -> str:
    """A ``graphslam`` prelude: once ``trigger`` exists the robot's main loop raises ``MemoryError`` (as the
    unbounded merge of issue 10 did); when the file says ``hang``, closing the transport never returns either."""
    return f"""
import os, threading, node.swarm_node as sn
TRIGGER = {str(trigger)!r}
_perceive, _close = sn.SwarmNode.perceive, sn.SwarmNode.close
def perceive(self, stamp):
    if os.path.exists(TRIGGER):
        raise MemoryError("injected: a union canvas of 11 GB")
    return _perceive(self, stamp)
def close(self):
    if os.path.exists(TRIGGER) and open(TRIGGER).read() == "hang":
        threading.Event().wait()
    return _close(self)
sn.SwarmNode.perceive, sn.SwarmNode.close = perceive, close
"""


def read_summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def wait_for(condition, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if condition():
                return
        except (OSError, ValueError, KeyError):  # a file not written yet
            pass
        time.sleep(0.2)
    raise AssertionError("condition not met in time")


def mount_tmpfs(folder: Path, size: str) -> str | None:
    """Mount a tmpfs of ``size`` on ``folder``; None, or why it cannot be mounted here."""
    folder.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                             capture_output=True, text=True, check=False)
    return None if mounted.returncode == 0 else mounted.stderr.strip() or "mount failed"


def unmount(folder: Path) -> None:
    subprocess.run(["umount", "-l", str(folder)], check=False)


@contextlib.contextmanager
def small_tmpfs(folder: Path, size: str = "4m") -> Iterator[Path]:
    """A tmpfs of ``size`` mounted on ``folder`` (skips the test where mounting is not permitted)."""
    cannot = mount_tmpfs(folder, size)
    if cannot is not None:
        pytest.skip(f"cannot mount a tmpfs here: {cannot}")
    try:
        yield folder
    finally:
        unmount(folder)


def fill_up(folder: Path) -> Path:
    """Write a file into ``folder`` until its file system is full; returns the file (delete it to make room)."""
    filler = folder / "filler"
    with contextlib.suppress(OSError), open(filler, "wb") as f:
        while True:
            f.write(b"\0" * 65536)
            f.flush()
    return filler


def remount(folder: Path, mode: str) -> None:
    """Remount ``folder``'s tmpfs ``ro`` or ``rw``."""
    subprocess.run(["mount", "-o", f"remount,{mode}", str(folder)], check=True)
