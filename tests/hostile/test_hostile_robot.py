"""Two `graphslam robot` processes on fake devices over loopback Zenoh, a rogue peer, a failing disk and a crash.

The robots (an HMAC-signed swarm of ids 0, 1, 2; the rogue speaks as 2, a
compromised member) run on `python -m hardware.fakes robot` devices. Robot 1
runs once first, and the rogue records its messages; then both robots run
and the rogue replays that recording, sends maps of absurd geometry and
forged ids. Robot 0 writes to a small tmpfs that is filled up and later
remounted read-only. At the end a fault is injected into each robot's main
loop (the crash of finding 1, as if unfixed): robot 0 shuts down in order,
robot 1's transport close hangs as well, and both must exit non-zero within
10 s. Issue 10: findings 7 and 8 and the end-to-end run.
"""

from __future__ import annotations

import math
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from common.types import Pose2
from occupancy import MapImage
from tests.robot_harness import (
    ROOT,
    fake_robot,
    fault_prelude,
    fill_up,
    free_port,
    graphslam,
    mount_tmpfs,
    read_summary,
    remount,
    robot_config,
    unmount,
    wait_for,
)

KEY = "e2e hostile swarm key"


class RoguePeer:
    """``tests/hostile/rogue_peer.py`` in a process; its answers are read by a thread, so waiting can time out."""

    def __init__(self, port: int, log: Path) -> None:
        args = ["--swarm", "e2e", "--key", KEY, "--listen", f"tcp/127.0.0.1:{port}", "--record", "1", "--as", "2"]
        with open(log, "w") as err:
            self.proc = subprocess.Popen([sys.executable, "-m", "tests.hostile.rogue_peer", *args], cwd=ROOT, text=True,
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err)
        self._lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: [self._lines.put(line.strip()) for line in self.proc.stdout], daemon=True).start()
        self.expect("listening")

    def expect(self, line: str, timeout: float = 20.0) -> None:
        assert self._lines.get(timeout=timeout) == line

    def command(self, name: str) -> int:
        self.proc.stdin.write(f"{name}\n")
        self.proc.stdin.flush()
        done, command, sent = self._lines.get(timeout=10).split()
        assert (done, command) == ("done", name)
        return int(sent)

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait()


def _refused(summary: dict) -> int:
    """Map and pose messages refused or ignored, whatever the reason."""
    agent = summary["agent"]
    return sum(agent["decode_errors"].values()) + sum(agent["ignored"].values())


def _reason(summary: dict, reason: str) -> int:
    """Messages refused or ignored for ``reason``."""
    agent = summary["agent"]
    return agent["decode_errors"].get(reason, 0) + agent["ignored"].get(reason, 0)


def _from(summary: dict, robot: int, count: str) -> int:
    return summary["agent"]["per_source"].get(str(robot), {}).get(count, 0)


def _err(log: Path) -> str:
    return log.with_suffix(".err").read_text()


def _replay_does_not_silence_robot_1(rogue: RoguePeer, out0: Path) -> None:
    before = read_summary(out0)
    assert rogue.command("replay") == 2
    wait_for(lambda: _from(read_summary(out0), 1, "received") >= _from(before, 1, "received") + 4, 15)
    after = read_summary(out0)
    refused = [sum(summary["agent"]["decode_errors"].values()) for summary in (before, after)]
    assert refused[1] >= refused[0] + 2  # the recorded map and pose, refused by the decoder
    assert after["agent"]["poses_received"] > before["agent"]["poses_received"] + 10


def _hostile_maps_are_refused(rogue: RoguePeer, outs: tuple[Path, Path]) -> None:
    before = [read_summary(out) for out in outs]
    hostile = rogue.command("geometry") - 1 + rogue.command("forge")
    time.sleep(3.0)
    for out, old in zip(outs, before):
        now = read_summary(out)
        assert 2 in now["peers"]  # the rogue's pose arrived: its maps reached the geometry checks
        assert _from(now, 2, "accepted") == 0
        assert _reason(now, "bad_geometry") >= _reason(old, "bad_geometry") + 3
        assert _refused(now) >= _refused(old) + hostile
        assert set(now["agent"]["per_source"]) <= {"0", "1", "2"}  # no state for ids outside the swarm
        assert now["runtime"]["scans"] > old["runtime"]["scans"] + 10  # still mapping
        x0, y0, x1, y1 = MapImage.load(out / "global_map.yaml").extent
        assert -10 < x0 < x1 < 10 and -10 < y0 < y1 < 10  # the global map is this room's


def _a_failing_disk_is_survived(disk: Path, out0: Path, log0: Path, robots: list[subprocess.Popen]) -> None:
    """Robot 0's disk fills up, then turns read-only: warnings, the robot runs on, and saves again after."""
    for fault, symptom in (("full", "No space left on device"), ("read-only", "Read-only file system")):
        scans = read_summary(out0)["runtime"]["scans"]
        if fault == "full":
            filler = fill_up(disk)
        else:
            remount(disk, "ro")
        wait_for(lambda symptom=symptom: symptom in _err(log0), 10)
        time.sleep(2.0)
        assert all(robot.poll() is None for robot in robots)
        if fault == "full":
            filler.unlink()
        else:
            remount(disk, "rw")
        wait_for(lambda scans=scans: read_summary(out0)["runtime"]["scans"] > scans + 20, 10)
    warnings = [line for line in _err(log0).splitlines() if line.startswith(f"cannot save to {out0}")]
    assert len(warnings) >= 2 and all("the maps stay in memory" in w for w in warnings)
    assert read_summary(out0)["runtime"]["save_failures"] >= len(warnings)


@pytest.mark.slow  # about 35 s of real time
def test_two_robots_outlast_a_rogue_peer_a_failing_disk_and_exit_promptly_on_a_crash(tmp_path):
    starts = [Pose2(2.0, -1.2, 0.0), Pose2(-2.0, 1.2, math.pi)]
    ports = [free_port(), free_port(), free_port()]  # robot 0, robot 1, the rogue
    triggers = [tmp_path / "crash-0", tmp_path / "crash-1"]
    logs = [tmp_path / "robot0.log", tmp_path / "robot1.log"]
    disk = tmp_path / "disk"
    cannot_mount = mount_tmpfs(disk, "16m")  # robot 0 writes there
    outs = (disk / "out0", tmp_path / "out1")

    def config(robot_id: int, out: Path) -> Path:
        endpoints = [f"tcp/127.0.0.1:{ports[1 - robot_id]}", f"tcp/127.0.0.1:{ports[2]}"]
        return robot_config(tmp_path, robot_id, starts[robot_id], ports[:2], {
            "protocol": {"swarm_ids": [0, 1, 2], "key": KEY},
            "zenoh": {"endpoints": endpoints},
            "output": {"directory": str(out)},
        })

    procs: list[subprocess.Popen] = []  # to stop, whatever happens
    rogue: RoguePeer | None = None
    try:
        procs += [fake_robot(tmp_path, i, p) for i, p in enumerate(starts)]
        rogue = RoguePeer(ports[2], tmp_path / "rogue.err")
        # robot 1's first session, which the rogue records; robot 0 never hears it
        first = graphslam(tmp_path / "robot1-first.log", "robot", "--config", str(config(1, tmp_path / "first")))
        procs.append(first)
        rogue.expect("recorded")
        first.send_signal(signal.SIGTERM)
        assert first.wait(timeout=20) == 0, _err(tmp_path / "robot1-first.log")

        robots = [graphslam(logs[i], "robot", "--config", str(config(i, out)), prelude=fault_prelude(triggers[i]))
                  for i, out in enumerate(outs)]
        procs += robots
        wait_for(lambda: _from(read_summary(outs[0]), 1, "received") >= 2 and _from(read_summary(outs[1]), 0, "received") >= 2,
                 40)
        exchanged = [read_summary(out) for out in outs]
        _replay_does_not_silence_robot_1(rogue, outs[0])
        _hostile_maps_are_refused(rogue, outs)
        if cannot_mount is None:
            _a_failing_disk_is_survived(disk, outs[0], logs[0], robots)
        final = [read_summary(out) for out in outs]
        for i in (0, 1):  # exchanging all along, and accepting from each other
            assert _from(final[i], 1 - i, "received") >= _from(exchanged[i], 1 - i, "received") + 5
            assert _from(final[i], 1 - i, "accepted") >= 1

        # a crash in the main loop: exit 1 within 10 s, in order (robot 0) or by the watchdog (robot 1)
        triggers[0].write_text("crash")
        triggers[1].write_text("hang")
        started = time.monotonic()
        codes = [robot.wait(timeout=10) for robot in robots]
        elapsed = time.monotonic() - started
        assert read_summary(outs[0])["runtime"]["saves"] > final[0]["runtime"]["saves"]  # the best-effort final save
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        if rogue is not None:
            rogue.stop()
        if cannot_mount is None:
            unmount(disk)
    assert codes == [1, 1] and elapsed < 10.0
    assert _err(logs[0]).splitlines()[-1] == "error: robot stopped: MemoryError: injected: a union canvas of 11 GB"
    assert "shutdown did not finish within 5 s; exiting with code 1" in _err(logs[1])
    if cannot_mount is not None:
        pytest.skip(f"everything but the full and read-only disk passed; no tmpfs to test those on: {cannot_mount}")
