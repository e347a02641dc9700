"""The files of one simulated run, under ``<out>/<scenario>/seed-<n>/``.

::

    <robot>/map.*, global_map.*, trajectory.tum, summary.json
                                the robot's files, named as in every mode (node.outputs);
                                summary.json holds the exchange statistics (every gate
                                decision) and the SLAM summary
    <robot>/truth.tum, odometry.tum
                                true and raw-odometry poses at the trajectory's stamps
    merged_local.yaml|<n>.pgm   the merge of all local maps with equal contribution
    truth.yaml|<n>.pgm          the true arena at the grid resolution
    figures/*.png               thesis-palette renderings with legends (<robot>_global.png,
                                merged_local.png); map-style figures (<robot>_local_map.png,
                                <robot>_global_map.png, truth.png, sim.map_figures); the
                                exchange timeline (timeline.png, sim.timeline)
    figures/animation.gif       the run animated, with --animate (sim.animation)
    measures.json               the run's numbers (sim.measures)
"""

from __future__ import annotations

from pathlib import Path

from common.files import write_json
from graphslam.trajectory import write_tum
from node.outputs import write_robot
from sim.animation import Frame, write_animation
from sim.consensus import equal_merge
from sim.figures import consensus_figure, global_figure
from sim.map_figures import write_map_figures
from sim.runner import RunResult
from sim.timeline import write_timeline


def run_directory(out: str | Path, scenario: str, seed: int) -> Path:
    return Path(out) / scenario / f"seed-{seed}"


def write_run(result: RunResult, measures: dict, out: str | Path, frames: list[Frame] | None = None) -> Path:
    """Write every file of ``result`` (and the animation of ``frames``, when given); return the run's directory."""
    folder = run_directory(out, result.scenario, result.seed)
    folder.mkdir(parents=True, exist_ok=True)
    for robot in result.robots:
        rdir = write_robot(
            folder / robot.name, robot.local_map, robot.global_map, robot.estimate.pairs(),
            {"protocol": robot.protocol, "slam": robot.slam},
        )
        if robot.global_map is not None:
            global_figure(robot.global_map, folder / "figures" / f"{robot.name}_global.png", f"{robot.name} global map")
        write_tum(rdir / "truth.tum", robot.truth.pairs())
        write_tum(rdir / "odometry.tum", robot.odometry.pairs())
    local_maps = [r.local_map for r in result.robots if r.local_map is not None]
    if local_maps:
        equal_merge(local_maps).save(folder / "merged_local.yaml")
        consensus_figure(local_maps, folder / "figures" / "merged_local.png", f"{result.scenario} seed {result.seed}: merge of the local maps")
    result.truth_map.save(folder / "truth.yaml")
    write_map_figures(result, folder / "figures")
    write_timeline(result, folder / "figures" / "timeline.png")
    if frames:
        write_animation(result, frames, folder / "figures" / "animation.gif")
    write_json(folder / "measures.json", measures)
    return folder
