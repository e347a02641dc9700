"""The files one robot writes, with the same names whatever the mode (`map`, `sim`, `swarm`, `robot`)::

    map.yaml, map.<n>.pgm     its own map (the protocol's local map L): map_server files, the YAML naming
                              its image version
    map.png                   a rendering of it with the trajectory
    global_map.yaml, .<n>.pgm, .png
                              its global map G (swarm modes, once it exists)
    trajectory.tum            every fed scan's pose estimate (evo's TUM format)
    summary.json              what was read, built and decided (counts, the protocol's statistics)

Each file is replaced atomically (``common.files``); each save of a map writes
a new image version before the YAML that names it (``MapImage.save``), so a
reader never sees a new image beside old metadata.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.files import write_json
from common.types import Pose2
from graphslam.trajectory import write_tum
from occupancy.map_image import MapImage
from occupancy.render import render_png

MAP, GLOBAL_MAP, TRAJECTORY, SUMMARY = "map", "global_map", "trajectory.tum", "summary.json"


def save_map(image: MapImage, folder: Path, name: str, trajectory_xy: np.ndarray | None = None) -> None:
    """``name``.yaml + ``name``.<n>.pgm (map_server) and ``name``.png, upscaled to be readable, with the trajectory
    drawn when it has two poses."""
    image.save(folder / f"{name}.yaml")
    trajectories = {"trajectory": trajectory_xy} if trajectory_xy is not None and len(trajectory_xy) >= 2 else None
    render_png(image, folder / f"{name}.png", trajectories, scale=None)


def write_robot(
    folder: str | Path,
    local_map: MapImage | None,
    global_map: MapImage | None,
    trajectory: list[tuple[float, Pose2]],
    summary: dict,
) -> Path:
    """Every file of one robot into ``folder`` (the maps it has); returns ``folder``."""
    folder = Path(folder)
    xy = np.array([[p.x, p.y] for _, p in trajectory]).reshape(-1, 2)
    for name, image in ((MAP, local_map), (GLOBAL_MAP, global_map)):
        if image is not None:
            save_map(image, folder, name, xy)
    write_tum(folder / TRAJECTORY, trajectory)
    write_json(folder / SUMMARY, summary)
    return folder
