"""`graphslam map`: one recorded log through the online engine, files out.

Writes ``map.yaml`` + ``map.<n>.pgm`` (map_server), ``map.png`` (rendering with the
trajectory), ``trajectory.tum`` (every scan's optimised pose, for evo) and
``summary.json`` (what was read, skipped, built, and how fast).
"""

from __future__ import annotations

import time
from pathlib import Path

from common.types import Odometry, Pose2, Scan
from graphslam.readers import open_log
from graphslam.slam import GraphSlam
from node.config import MapConfig
from node.outputs import MAP, TRAJECTORY, write_robot
from node.status_line import StatusLine
from occupancy.grid import rasterise


def map_log(log: str | Path, out_dir: str | Path, config: MapConfig, progress: bool = True) -> dict:
    """Run SLAM over ``log`` and write the outputs into ``out_dir``; returns the summary."""
    started = time.perf_counter()
    rc = config.reader
    reader = open_log(
        log,
        scan_topic=rc.scan_topic,
        odom_topic=rc.odom_topic,
        odom_frame=rc.odom_frame,
        base_frame=rc.base_frame,
        flaser_range_max=rc.flaser_range_max,
        max_line_bytes=rc.max_line_bytes,
        max_chunk_bytes=rc.max_chunk_bytes,
    )
    slam = GraphSlam(config.slam, initial_pose=Pose2(*config.initial_pose))
    scans: list[Scan] = []
    first_stamp = last_stamp = None
    with StatusLine(progress) as status:
        for item in reader:
            if isinstance(item, Odometry):
                slam.add_odometry(item)
                continue
            if slam.add_scan(item) is None:
                continue
            scans.append(item)
            first_stamp = item.stamp if first_stamp is None else first_stamp
            last_stamp = item.stamp
            if progress and len(scans) % 25 == 0:
                status.show(
                    f"{len(scans)} scans · {len(slam.keyframes)} keyframes · "
                    f"{len(slam.loop_closures)} loop closures · log t+{last_stamp - first_stamp:.0f} s"
                )

        def second_look(k: int, keyframes: int) -> None:
            if k % 50 == 0:
                status.show(f"{len(scans)} scans · loops looked for once more: keyframe {k} of {keyframes}")

        slam.finish(second_look)  # then the final optimisation
        status.show(f"{len(scans)} scans · map")
        trajectory = slam.trajectory()
        grid_map = rasterise([p for _, p in trajectory], scans, config.grid) if scans else None
    wall = time.perf_counter() - started
    duration = (last_stamp - first_stamp) if scans else 0.0
    outputs = {"map": f"{MAP}.yaml", "png": f"{MAP}.png"} if grid_map is not None else {}
    summary = {
        "log": str(log),
        "description": reader.description,
        "has_odometry": reader.has_odometry,
        "reader": dict(reader.stats),
        "slam": slam.summary(),
        "log_duration_s": round(duration, 3),
        "wall_time_s": round(wall, 3),
        "real_time_factor": round(duration / wall, 2) if wall > 0 else None,
        "outputs": {**outputs, "trajectory": TRAJECTORY},
    }
    write_robot(out_dir, grid_map, None, trajectory, summary)
    return summary
