"""Regenerate docs/mit-csail-*.png and the consistency figures quoted in docs/mit-csail.md.

    python docs/make_mit_figures.py [../shared/data/mit-csail.clf]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from common.types import Odometry, Scan
from graphslam.readers import open_log
from graphslam.trajectory import read_tum
from node.config import MapConfig
from node.offline import map_log
from occupancy.grid import rasterise
from occupancy.metrics import stray_returns
from occupancy.render import render_png

HERE = Path(__file__).resolve().parent


def main() -> None:
    log = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE.parent / ".." / "shared" / "data" / "mit-csail.clf"
    config = MapConfig()
    items = list(open_log(log))
    scans = [i for i in items if isinstance(i, Scan)]
    odometry = [i.pose for i in items if isinstance(i, Odometry)]
    with tempfile.TemporaryDirectory() as tmp:
        map_log(log, tmp, config, progress=False)
        traj = read_tum(Path(tmp) / "trajectory.tum")
    slam = [traj.pose(i) for i in range(len(traj.stamps))]
    for name, poses in (("slam", slam), ("odometry", odometry)):
        grid_map = rasterise(poses, scans, config.grid)
        xy = np.array([[p.x, p.y] for p in poses])
        render_png(grid_map, HERE / f"mit-csail-{name}.png", {name: xy})
        for r in (10.0, 30.0):
            checked = rasterise(poses, scans, config.grid.model_copy(update={"max_usable_range": r}))
            print(f"{name:9s} stray returns within {r:4.0f} m: {stray_returns(checked, poses, scans, r):.3f}")


if __name__ == "__main__":
    main()
