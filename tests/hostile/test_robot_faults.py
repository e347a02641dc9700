"""Faults of the robot process itself: a disk that fills up or turns read-only, a fatal error, a shutdown that
hangs, and a reader of the map files racing the writer (issue 10, findings 7 and 8)."""

from __future__ import annotations

import logging
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from common.settings import dump_config
from exchange import AgentConfig, InProcessBus, SwarmAgent
from hardware.runtime import RobotRuntime
from occupancy import FREE, OCCUPIED, MapFormatError, MapImage
from tests.robot_harness import (
    ROOT,
    deviceless_config,
    fill_up,
    graphslam,
    read_summary,
    remount,
    small_tmpfs,
)

# --------------------------------------------------------------------------- the map pair


def _numbered_map(k: int) -> MapImage:
    """Map ``k``: its shape, origin and pixels all say ``k``, so a torn pair is seen."""
    return MapImage(np.full((10 + k % 7, 12 + k % 5), k % 200, np.uint8), 0.05, float(k), -float(k))


def test_a_reader_never_sees_a_new_image_beside_old_metadata(tmp_path):
    stop, torn, loads, missing = threading.Event(), [], [0], [0]

    def read() -> None:
        while not stop.is_set():
            try:
                image = MapImage.load(tmp_path / "map.yaml")
            except MapFormatError:  # not written yet
                missing[0] += 1
                continue
            k = int(image.origin_x)
            loads[0] += 1
            if image.pixels.shape != _numbered_map(k).pixels.shape or image.pixels[0, 0] != k % 200:
                torn.append(k)

    reader = threading.Thread(target=read)
    reader.start()
    try:
        for k in range(1, 61):
            _numbered_map(k).save(tmp_path / "map.yaml")
            time.sleep(0.001)
    finally:
        stop.set()
        reader.join()
    assert loads[0] >= 20 and torn == []
    meta = yaml.safe_load((tmp_path / "map.yaml").read_text())
    assert meta["image"] == "map.60.pgm"  # relative, as map_server wants
    assert sorted(p.name for p in tmp_path.glob("map*.pgm")) == ["map.59.pgm", "map.60.pgm"]
    assert not list(tmp_path.glob(".*"))  # no staged leftovers


def test_versions_count_past_the_highest_and_replace_an_unversioned_image(tmp_path):
    image = MapImage(np.full((4, 6), FREE, np.uint8), 0.1, 1.0, 2.0)
    (tmp_path / "map.pgm").write_bytes(b"P5 legacy")  # from an older run
    (tmp_path / "map.41.pgm").write_bytes(b"P5 older")
    (tmp_path / "global_map.90.pgm").write_bytes(b"P5 another map")
    image.save(tmp_path / "map.yaml")
    assert yaml.safe_load((tmp_path / "map.yaml").read_text())["image"] == "map.42.pgm"
    image.save(tmp_path / "map.yaml")
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["global_map.90.pgm", "map.42.pgm", "map.43.pgm", "map.yaml"]
    loaded = MapImage.load(tmp_path / "map.yaml")
    assert np.array_equal(loaded.pixels, image.pixels) and (loaded.origin_x, loaded.origin_y) == (1.0, 2.0)


# --------------------------------------------------------------------------- the disk


def _robot_with_a_map(tmp_path: Path, out: Path) -> tuple[RobotRuntime, InProcessBus, SwarmAgent]:
    """A robot without devices, saving to ``out`` every 0.2 s, that has accepted a peer's map."""
    bus = InProcessBus()
    config = deviceless_config(tmp_path, camera={"mode": "never"},
                               output={"directory": str(out), "save_interval_s": 0.2})
    runtime = RobotRuntime(config, transport=bus.endpoint(0))
    peer = SwarmAgent(1, AgentConfig(swarm_ids=[0, 1]), bus.endpoint(1))
    pixels = np.full((20, 20), FREE, np.uint8)
    pixels[0] = OCCUPIED
    peer.set_pose(0.0, 0.6, 0.5, 0.0)
    peer.set_local_map(0.0, MapImage(pixels, 0.05, 0.0, 0.0))
    runtime.step(timeout_s=0.01)  # shares its own pose
    bus.deliver_due(math.inf)
    peer.perceive(1.0)
    bus.deliver_due(math.inf)
    assert runtime.node.global_map is not None
    return runtime, bus, peer


@pytest.mark.parametrize("fault, message", [("full", "No space left on device"), ("read-only", "Read-only file system")])
def test_a_failing_disk_is_a_warning_and_the_robot_saves_again_once_it_recovers(tmp_path, caplog, fault, message):
    with small_tmpfs(tmp_path / "disk") as disk:
        out = disk / "robot"
        runtime, _, _ = _robot_with_a_map(tmp_path, out)
        out.mkdir(exist_ok=True)  # the robot keeps its message epoch there already
        if fault == "full":
            filler = fill_up(disk)
        else:
            remount(disk, "ro")
        caplog.set_level(logging.WARNING, logger="hardware.runtime")
        result: dict = {}
        worker = threading.Thread(target=lambda: result.update(runtime.run(duration_s=2.0, status_stream=sys.stderr)))
        worker.start()
        deadline = time.monotonic() + 5
        while runtime.counts["save_failures"] < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert runtime.counts["save_failures"] >= 3 and worker.is_alive()  # failing saves, the robot runs on
        assert runtime.node.global_map is not None  # the maps stay in memory
        if fault == "full":
            filler.unlink()
        else:
            remount(disk, "rw")
        worker.join(10)
        assert not worker.is_alive()
        warnings = [r.getMessage() for r in caplog.records if r.name == "hardware.runtime"]
        assert warnings and all(f"cannot save to {out}" in w and message in w for w in warnings)
        assert "the maps stay in memory" in warnings[0] and len(warnings) == runtime.counts["save_failures"]
        assert runtime.shutdown_errors == []  # saving again: the final save succeeded
        saved = read_summary(out)
        assert saved["runtime"]["save_failures"] >= 3 and saved["runtime"]["saves"] > saved["runtime"]["save_failures"]
        assert MapImage.load(out / "global_map.yaml").pixels.shape == (20, 20)
        assert result["runtime"]["save_failures"] == saved["runtime"]["save_failures"]


def test_a_final_save_that_fails_is_a_shutdown_error(tmp_path):
    with small_tmpfs(tmp_path / "disk") as disk:
        runtime, _, _ = _robot_with_a_map(tmp_path, disk / "robot")
        fill_up(disk)
        summary = runtime.shutdown()
    assert summary["runtime"]["save_failures"] == 1
    [error] = runtime.shutdown_errors
    assert error.startswith(f"the final save to {disk / 'robot'} failed: [Errno 28] No space left on device")


def test_graphslam_robot_exits_1_in_one_line_when_even_its_final_save_fails(tmp_path):
    with small_tmpfs(tmp_path / "disk") as disk:
        config = deviceless_config(tmp_path, camera={"mode": "never"}, zenoh={"listen": [], "multicast_scouting": False},
                                   output={"directory": str(disk / "robot"), "save_interval_s": 0.5})
        (tmp_path / "robot.yaml").write_text(dump_config(config))
        fill_up(disk)
        robot = graphslam(tmp_path / "robot.log", "robot", "--config", str(tmp_path / "robot.yaml"), "--duration", "1.5")
        assert robot.wait(timeout=30) == 1
    err = (tmp_path / "robot.err").read_text().splitlines()
    assert sum(line.startswith(f"cannot save to {disk / 'robot'}: [Errno 28]") for line in err) >= 2  # periodic
    assert err[-1].startswith(f"error: robot stopped: the final save to {disk / 'robot'} failed: [Errno 28]")


# --------------------------------------------------------------------------- fatal errors


def _other_threads_holding_the_process() -> list[str]:
    return [t.name for t in threading.enumerate() if not t.daemon and t is not threading.main_thread()]


def test_a_fatal_error_saves_what_it_has_closes_zenoh_and_propagates(tmp_path, monkeypatch):
    from exchange.zenoh_transport import ZenohTransport

    transport = ZenohTransport(0, "fatal", [], ["tcp/127.0.0.1:0"], multicast_scouting=False)
    config = deviceless_config(tmp_path, camera={"mode": "never"}, output={"directory": str(tmp_path / "out")})
    runtime = RobotRuntime(config, transport=transport)
    assert _other_threads_holding_the_process()  # Zenoh's, which would keep the process alive
    passes = []

    def step(timeout_s: float) -> None:
        passes.append(timeout_s)
        if len(passes) == 5:
            raise MemoryError("union canvas of 11 GB")

    monkeypatch.setattr(runtime, "step", step)
    seen: list[BaseException] = []
    with pytest.raises(MemoryError, match="11 GB"):
        runtime.run(status_stream=sys.stderr, on_fatal=lambda exc: seen.append(exc))
    assert len(passes) == 5 and isinstance(seen[0], MemoryError)
    assert read_summary(tmp_path / "out")["runtime"]["saves"] == 1  # the best-effort final save
    assert runtime.shutdown_errors == []
    time.sleep(0.2)
    assert _other_threads_holding_the_process() == []  # the session is closed: the process can exit


def test_the_watchdog_ends_a_process_whose_shutdown_hangs():
    code = (
        "import sys, threading\n"
        "from hardware.fatal import arm_exit_watchdog\n"
        "threading.Thread(target=threading.Event().wait).start()  # a non-daemon thread that never ends\n"
        "if sys.argv[1] == 'armed':\n"
        "    arm_exit_watchdog(1.0, 3)\n"
        "raise SystemExit(0)\n"
    )
    started = time.monotonic()
    armed, unarmed = (subprocess.Popen([sys.executable, "-c", code, mode], cwd=ROOT, stderr=subprocess.PIPE, text=True)
                      for mode in ("armed", "unarmed"))
    try:
        assert armed.wait(timeout=10) == 3
        elapsed = time.monotonic() - started
        assert 1.0 <= elapsed < 5.0
        assert "shutdown did not finish within 1 s; exiting with code 3" in armed.stderr.read()
        assert unarmed.poll() is None  # without it, the process would still be waiting
    finally:
        for proc in (armed, unarmed):
            proc.kill()
            proc.wait()
