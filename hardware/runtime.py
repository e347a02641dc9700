"""`graphslam robot`: one robot of the swarm on its own hardware (the thesis' real-world controller, ch. 3.2).

Threads: one per driver (YDLidar X4 scans, RVR odometry, camera detections), each
opening its device, streaming into a queue and reconnecting with exponential
back-off when the device dies (``hardware.supervision``). The main loop owns
everything else: it feeds the robot's ``SwarmNode`` (online graph SLAM), which
shares the pose estimate on every scan, re-rasterises the local map every
``protocol.map_update_interval`` and publishes the global map when the detector
sees a robot, and takes the camera's sightings (``hardware.camera_feed``: range and
bearing, attributed by the identity rule) for the peer frames of ``protocol.frames:
unknown``; it decides the next wheel command (ballistic random walk with
lidar obstacle avoidance, external commands, or none), and writes the maps, the
trajectory and the statistics to the output directory periodically and on stop
(Ctrl-C, SIGTERM, ``--duration``), so a stop loses nothing.

A dead driver never ends the run: the map built so far is kept and still
shared, received maps are still merged and relayed, and the motors stay stopped
while the lidar is down. Nor does a failed periodic save (disk full, read-only):
it is logged and counted, the maps stay in memory, the next period retries.
A fatal error (an exception escaping the main loop, a failed final save) ends
the process non-zero within seconds (``run_robot``, ``hardware.fatal``).
Stamps are ``time.monotonic()`` seconds, the drivers' clock (a Raspberry Pi
has no RTC, its wall clock jumps when NTP syncs).

The settings are ``hardware.robot_config``'s, the wheel commands ``hardware.driving``'s,
the RVR sessions' odometry is stitched by ``hardware.odometry_stitch``, the status
line is ``hardware.status``'s and the files are ``node.outputs``'. With ``--serve`` the
main loop also feeds the live view (``node.live_state.RunFeed``: one flag test a pass
unless a page is watching).
"""

from __future__ import annotations

import logging
import math
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from common.types import Odometry, Pose2, Scan
from exchange.transport import Transport
from hardware.camera_feed import CameraFeed
from hardware.driving import ExternalCommands, LidarRandomWalk
from hardware.fatal import FATAL_EXIT_S, RobotFatalError, arm_exit_watchdog, best_effort
from hardware.odometry_stitch import OdometryStitcher
from hardware.robot_config import RobotConfig
from hardware.rvr import RvrError, SpheroRvr
from hardware.status import ScanRate, Status, format_status
from hardware.supervision import DeviceLink
from hardware.ydlidar import YdlidarError, YdlidarX4
from node.live_state import RunFeed
from node.live_view import LiveView
from node.outputs import write_robot
from node.swarm_node import SwarmNode

log = logging.getLogger(__name__)


def _with_kept_epoch(config: RobotConfig) -> RobotConfig:
    """``config`` with its message epoch kept beside its maps unless a file is named: a Pi has no RTC,
    and a restart before NTP must not sort below the robot's last session (exchange.freshness)."""
    if config.protocol.epoch_file is not None:
        return config
    protocol = config.protocol.model_copy(update={"epoch_file": str(Path(config.output.directory) / "epoch")})
    return config.model_copy(update={"protocol": protocol})


class RobotRuntimeError(Exception):
    """The runtime cannot start (for example a Zenoh endpoint that does not parse)."""


class RobotRuntime:
    """The drivers, the swarm node and the behaviour of one robot; ``run()`` until stopped."""

    def __init__(self, config: RobotConfig, transport: Transport | None = None, view: LiveView | None = None) -> None:
        """``transport`` defaults to a Zenoh session built from ``config.zenoh``; ``view`` shows the robot live."""
        self.config = config
        self.stop_event = threading.Event()
        rc = config.robot
        if transport is None:
            transport = self._zenoh_transport()
        self.node = SwarmNode(rc.id, _with_kept_epoch(config), transport, Pose2(*rc.initial_pose), clock=time.monotonic)
        self.lidar = YdlidarX4(config.lidar)
        self.rvr = SpheroRvr(config.rvr)
        stop, rec = self.stop_event, config.reconnect
        self.camera = CameraFeed(config.camera, rec, stop, rc.id, config.protocol.swarm_ids)
        self.links = {
            "lidar": DeviceLink("lidar", self.lidar.open, self.lidar.scans, self.lidar.close, (YdlidarError,), rec, stop, 8),
            "rvr": DeviceLink("rvr", self.rvr.open, self._stitched_odometry, self.rvr.close, (RvrError,), rec, stop,
                              256),
        }
        if self.camera.link is not None:
            self.links["camera"] = self.camera.link
        bc = config.behaviour
        self.walk = LidarRandomWalk(bc, np.random.default_rng(bc.seed)) if bc.mode == "random_walk" else None
        self.external = ExternalCommands(bc.external_timeout_s) if bc.mode == "external" else None
        self._stitcher = OdometryStitcher()
        self.out_dir = Path(config.output.directory)
        self.started = time.monotonic()
        self.scan_rate = ScanRate()
        self.counts = {"scans": 0, "scans_dropped_by_slam": 0, "odometry": 0, "detections": 0, "robots_in_view": 0,
                       "sightings": 0, "unidentified": 0,
                       "maps_published": 0, "drive_errors": 0, "saves": 0, "save_failures": 0}
        self.shutdown_errors: list[str] = []  # what failed while shutting down (the final save, ...)
        self._last_drive: float | None = None
        self._motors_stopped = True
        self._last_pose_publish = -math.inf
        self.live = None if view is None else RunFeed(view, f"robot {rc.id}", [f"robot {rc.id}"], [self.node],
                                                      extra=self._live_extra, unit="scans")

    # --- construction helpers -------------------------------------------------
    def _zenoh_transport(self):
        from exchange.zenoh_transport import ZenohTransport

        zc = self.config.zenoh
        try:
            return ZenohTransport(
                self.config.robot.id, self.config.protocol.swarm_id, zc.endpoints, zc.listen, zc.multicast_scouting
            )
        except Exception as exc:  # zenoh raises its own ZError for bad locators and busy ports
            raise RobotRuntimeError(f"cannot open the Zenoh session: {exc}") from exc

    def _stitched_odometry(self) -> Iterator[Odometry]:
        """The RVR session's odometry (rvr thread), continued from where the previous session ended."""
        self._stitcher.new_session()
        for odom in self.rvr.odometry():
            yield self._stitcher.add(odom)

    # --- the loop -------------------------------------------------------------------
    def run(self, duration_s: float | None = None, status_stream: TextIO | None = None,
            on_fatal: Callable[[BaseException], object] | None = None) -> dict:
        """Run until ``stop_event`` (or ``duration_s``); returns the final statistics.

        An exception escaping the loop is fatal: it is logged, ``on_fatal(exc)`` is called (``run_robot``
        arms the exit watchdog), the shutdown saves what it can and closes the transport, and it propagates.
        """
        status_stream = status_stream if status_stream is not None else sys.stderr
        tty = status_stream.isatty()
        oc = self.config.output
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # the robot still maps and shares; every save retries
            log.warning("cannot create the output directory: %s (saves are retried every %g s)", exc, oc.save_interval_s)
        for link in self.links.values():
            link.start()
        if self.external is not None:
            self._start_external_reader()
        self.started = time.monotonic()
        deadline = None if duration_s is None else self.started + duration_s
        next_save = time.monotonic() + oc.save_interval_s
        next_status = time.monotonic()
        status_period = 0.5 if tty else oc.status_interval_s
        fatal = False
        try:
            while not self.stop_event.is_set():
                now = time.monotonic()
                if deadline is not None and now >= deadline:
                    break
                self.step(timeout_s=0.05)
                now = time.monotonic()
                if now >= next_save:
                    self._periodic_save()
                    next_save = now + oc.save_interval_s
                if now >= next_status:
                    line = format_status(self.status())
                    status_stream.write(f"\r\x1b[2K{line}" if tty else f"{line}\n")
                    status_stream.flush()
                    next_status = now + status_period
        except BaseException as exc:
            fatal = True
            log.critical("fatal error, shutting down: %r", exc, exc_info=True)
            if on_fatal is not None:
                on_fatal(exc)
            raise
        finally:
            if tty:
                status_stream.write("\n")
            summary = self.shutdown(fatal)
        return summary

    def step(self, timeout_s: float) -> None:
        """One pass: odometry, at most one scan (waiting up to ``timeout_s``), maps, sightings, driving."""
        for odom in self.links["rvr"].drain():
            self.node.add_odometry(odom)
            self.counts["odometry"] += 1
        try:
            scan = self.links["lidar"].out.get(timeout=timeout_s)
        except queue.Empty:
            scan = None
        now = time.monotonic()
        if scan is not None:
            self._on_scan(scan)
        elif not self.links["lidar"].up:
            self._stop_motors()
            if now - self._last_pose_publish >= 0.2:  # keep sharing a pose, so received maps stay in the gate
                self.node.coast(now)
                self._last_pose_publish = time.monotonic()
        if self._robot_in_view(now):
            self.counts["robots_in_view"] += 1
            if self.node.perceive(now):
                self.counts["maps_published"] += 1
        if self.live is not None:
            self.live.update(self.counts["scans"], now - self.started)

    def _robot_in_view(self, now: float) -> bool:
        """The camera saw a robot since the last pass; its sightings with a position go to the node."""
        detections, in_view, sightings = self.camera.take(now, self.node.peers)
        self.counts["detections"] += detections
        for sighting in sightings:
            self.node.sight(sighting)
            self.counts["sightings"] += 1
            self.counts["unidentified"] += sighting.robot_id is None
        return in_view

    def _on_scan(self, scan: Scan) -> None:
        self.counts["scans"] += 1
        self.scan_rate.add(scan.stamp)
        pose = self.node.add_scan(scan)  # shares the pose; the local map every map_update_interval
        if pose is None:
            self.counts["scans_dropped_by_slam"] += 1
            return
        self._last_pose_publish = time.monotonic()
        self._drive(scan)

    def _drive(self, scan: Scan) -> None:
        now = time.monotonic()
        dt = 0.1 if self._last_drive is None else min(max(now - self._last_drive, 0.01), 0.5)
        self._last_drive = now
        if self.walk is not None:
            left, right = self.walk.wheels(scan, dt)
        elif self.external is not None:
            left, right = self.external.wheels()
        else:
            return
        if not self.links["rvr"].up:
            return
        try:
            self.rvr.drive_tank(left, right)
            self._motors_stopped = left == 0.0 and right == 0.0
        except RvrError:
            self.counts["drive_errors"] += 1

    def _stop_motors(self) -> None:
        if self._motors_stopped or not self.links["rvr"].up:
            return
        try:
            self.rvr.stop()
            self._motors_stopped = True
        except RvrError:
            self.counts["drive_errors"] += 1

    def _start_external_reader(self) -> None:
        source = self.config.behaviour.external_source

        def read() -> None:
            try:
                if source == "-":
                    self.external.read_forever(sys.stdin)
                else:
                    with open(source) as stream:  # a FIFO blocks here until a writer appears
                        self.external.read_forever(stream)
            except OSError as exc:
                log.error("external commands from %s failed: %s", source, exc)

        threading.Thread(target=read, name="external-commands", daemon=True).start()

    # --- status and files -------------------------------------------------------------
    def status(self) -> Status:
        now = time.monotonic()
        received, accepted = self.node.maps_received_accepted()
        return Status(
            self.config.robot.id, now - self.started, self.scan_rate.rate(now), self.node.keyframe_count,
            received, accepted, len(self.node.peers),
            {name: link.up for name, link in self.links.items()},
        )

    def _live_extra(self) -> dict:
        """What the live view shows beyond the node: each driver up or down, the scan rate."""
        status = self.status()
        return {"devices": status.devices, "scan_rate_hz": round(status.scan_rate_hz, 2)}

    def statistics(self) -> dict:
        devices: dict[str, Any] = {name: link.summary() for name, link in self.links.items()}
        devices["lidar"]["driver"] = asdict(self.lidar.stats)
        rvr_stats = asdict(self.rvr.stats)
        rvr_stats["error_replies"] = {f"{d:02x}/{c:02x}": n for (d, c), n in rvr_stats["error_replies"].items()}
        devices["rvr"]["driver"] = rvr_stats
        if "camera" in devices:
            devices["camera"]["driver"] = self.camera.stats()  # frames, bad frames, sightings, ...
        if self.external is not None:
            devices["external"] = {"commands": self.external.commands, "bad_lines": self.external.bad_lines}
        pose = self.node.pose
        return {
            "robot_id": self.config.robot.id,
            "uptime_s": round(time.monotonic() - self.started, 3),
            "runtime": dict(self.counts),
            "pose": [pose.x, pose.y, pose.theta],
            "slam": self.node.summary(),  # the pose source's summary and the local-map rebuilds
            "peers": self.node.peers,  # robots whose pose this robot has heard
            "agent": self.node.protocol_stats(),
            "devices": devices,
        }

    def save(self) -> dict:
        """Write the maps, the trajectory and the statistics (``node.outputs.write_robot``); returns the statistics.

        ``OSError`` when the file system fails (counted in ``save_failures``; ``saves`` counts attempts)."""
        self.counts["saves"] += 1
        stats = self.statistics()
        node = self.node
        try:
            write_robot(self.out_dir, node.local_map, node.global_map, node.trajectory(), stats)
        except OSError:
            self.counts["save_failures"] += 1
            raise
        return stats

    def _periodic_save(self) -> None:
        """``save()``, where a failing file system (full, read-only) is not fatal: the maps stay in memory."""
        try:
            self.save()
        except OSError as exc:
            log.warning("cannot save to %s: %s (%d failed saves; the maps stay in memory, the next save is in %g s)",
                        self.out_dir, exc, self.counts["save_failures"], self.config.output.save_interval_s)

    def shutdown(self, fatal: bool = False) -> dict:
        """Stop the motors, close the drivers, optimise, write everything, close the agent; never raises.

        Each step is best effort (failures in ``shutdown_errors``) and the transport is closed whatever
        failed before, so that no Zenoh thread keeps the process alive. After a fatal error the final
        optimisation is skipped (the fault may lie there, and it takes time): the maps as they are are saved.
        """
        self.stop_event.set()
        self._motors_stopped = False
        failed = self.shutdown_errors
        best_effort("stopping the motors", self._stop_motors, failed)
        for name, device in (("lidar", self.lidar), ("rvr", self.rvr), ("camera", self.camera)):
            best_effort(f"closing the {name}", device.close, failed)
        for link in self.links.values():
            link.join(timeout=0.5 if fatal else 3.0)
        if not fatal:
            best_effort("the final optimisation", lambda: self.node.finish(time.monotonic()), failed)
        best_effort(f"the final save to {self.out_dir}", self.save, failed)
        best_effort("closing the transport", self.node.close, failed)
        if self.live is not None:
            self.live.finish()
        return self.statistics()


def run_robot(
    config: RobotConfig, duration_s: float | None = None, exit_after_s: float = FATAL_EXIT_S, view: LiveView | None = None
) -> dict:
    """Build the runtime and run it; SIGTERM and Ctrl-C stop it cleanly. Returns the final statistics.

    A fatal error (an exception escaping the loop, a failed shutdown step such
    as the final save) raises ``RobotFatalError`` with the exit watchdog armed:
    the process ends with code 1 within ``exit_after_s`` even if something hangs.
    """
    runtime = RobotRuntime(config, view=view)
    restore: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            restore[sig] = signal.signal(sig, lambda *_: runtime.stop_event.set())
    try:
        summary = runtime.run(duration_s, on_fatal=lambda _: arm_exit_watchdog(exit_after_s, 1))
    except Exception as exc:
        raise RobotFatalError(f"{type(exc).__name__}{f': {exc}' if str(exc) else ''}") from exc
    finally:
        for sig, handler in restore.items():
            signal.signal(sig, handler)
    if runtime.shutdown_errors:
        arm_exit_watchdog(exit_after_s, 1)
        raise RobotFatalError("; ".join(runtime.shutdown_errors))
    return summary
