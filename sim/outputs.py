"""The files of one simulated run, under ``<out>/<scenario>/seed-<n>/``.

A run of a sweep (``sim.sweep``) goes one level deeper, under the label of its
swept values: ``<out>/<scenario>/<label>/seed-<n>/`` (:func:`sweep_label`).

::

    <robot>/map.*, global_map.*, trajectory.tum, summary.json
                                the robot's files, named as in every mode (node.outputs);
                                summary.json holds the exchange statistics (every gate
                                decision) and the SLAM summary
    <robot>/truth.tum, odometry.tum
                                true and raw-odometry poses at the trajectory's stamps
    merged_local.yaml|<n>.pgm   the merge of all local maps with equal contribution (in the true frame)
    truth.yaml|<n>.pgm          the true arena at the grid resolution
    figures/*.png               thesis-palette renderings with legends (<robot>_global.png,
                                merged_local.png); map-style figures (<robot>_local_map.png,
                                <robot>_global_map.png, truth.png, sim.map_figures); the
                                exchange timeline (timeline.png, sim.timeline); not with
                                ``--no-figures``
    figures/animation.gif       the run animated, with --animate (sim.animation)
    measures.json               the run's numbers (sim.measures)
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

from common.files import write_json
from graphslam.trajectory import write_tum
from node.outputs import write_robot
from occupancy.map_image import MapImage
from sim.animation import Frame, write_animation
from sim.consensus import equal_merge
from sim.figures import consensus_figure, global_figure
from sim.frame_measures import in_world_frame
from sim.map_figures import write_map_figures
from sim.runner import RunResult
from sim.timeline import write_timeline

#: the run's exchange timeline, the last figure written: its presence says the run's figures are there
TIMELINE = Path("figures") / "timeline.png"
#: the run's animation (``--animate``)
ANIMATION = Path("figures") / "animation.gif"

#: characters a label keeps; any other becomes "_" (and the label gets a hash)
_UNSAFE = re.compile(r"[^A-Za-z0-9._=,+-]")
_MAX_LABEL = 80


def sweep_label(point: dict) -> str:
    """The folder name of a run's swept values, ``protocol.threshold=2,faults.latency=0.5`` ('' for none).

    Lists, mappings, values holding "," or "=" and characters a file name
    should not hold would make the readable part ambiguous (or too long): such
    labels end in a short hash of the values, so distinct values never share a folder.
    """
    plain = all(isinstance(v, (str, int, float)) and not {",", "="} & set(str(v)) for v in point.values())
    text = ",".join(f"{key}={value if isinstance(value, (str, int, float)) else json.dumps(value)}" for key, value in point.items())
    safe = _UNSAFE.sub("_", text)
    if plain and safe == text and len(text) <= _MAX_LABEL:
        return text
    digest = hashlib.sha256(json.dumps(point, sort_keys=True).encode()).hexdigest()[:10]
    return f"{safe[:_MAX_LABEL]}-{digest}"


def run_directory(out: str | Path, scenario: str, seed: int, sweep: dict | None = None) -> Path:
    """``<out>/<scenario>/seed-<n>``, or ``<out>/<scenario>/<label>/seed-<n>`` for a run of a sweep."""
    return Path(out) / scenario / sweep_label(sweep or {}) / f"seed-{seed}"


def write_run(
    result: RunResult, measures: dict, out: str | Path, frames: list[Frame] | None = None, sweep: dict | None = None,
    figures: bool = True,
) -> Path:
    """Write every file of ``result`` (and the animation of ``frames``, when given), ``measures.json`` last;
    return the run's directory. ``figures=False`` leaves out ``figures/*.png`` (the maps' own ``.png``
    renderings stay): about two thirds of a run's writing time and 40–50 % of its bytes, for large sweeps."""
    folder = run_directory(out, result.scenario, result.seed, sweep)
    folder.mkdir(parents=True, exist_ok=True)
    for robot in result.robots:
        rdir = write_robot(
            folder / robot.name, robot.local_map, robot.global_map, robot.estimate.pairs(),
            {"protocol": robot.protocol, "slam": robot.slam},
        )
        write_tum(rdir / "truth.tum", robot.truth.pairs())
        write_tum(rdir / "odometry.tum", robot.odometry.pairs())
    local_maps = [m for m in (in_world_frame(r).local_map for r in result.robots) if m is not None]
    if local_maps:
        equal_merge(local_maps).save(folder / "merged_local.yaml")
    result.truth_map.save(folder / "truth.yaml")
    if figures:
        _write_figures(result, local_maps, folder)
    if frames:
        write_animation(result, frames, folder / ANIMATION)
    write_json(folder / "measures.json", measures)
    return folder


def _write_figures(result: RunResult, local_maps: list[MapImage], folder: Path) -> None:
    """The run's ``figures/*.png`` into its ``folder``, the timeline (``TIMELINE``) last."""
    figures = folder / "figures"
    for robot in result.robots:
        if robot.global_map is not None:
            global_figure(robot.global_map, figures / f"{robot.name}_global.png", f"{robot.name} global map")
    if local_maps:
        consensus_figure(local_maps, figures / "merged_local.png", f"{result.scenario} seed {result.seed}: merge of the local maps")
    write_map_figures(result, figures)
    write_timeline(result, folder / TIMELINE)
