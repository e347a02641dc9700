"""Regenerate docs/thesis-1-rvr0-global-map.png and docs/thesis-1-timeline.png (quoted in the README).

    python docs/make_swarm_figures.py

The same figures every ``graphslam sim`` run writes into ``figures/``, for
``thesis-1`` seed 1: robot rvr0's global map and the run's exchange timeline.
"""

from __future__ import annotations

from pathlib import Path

from sim.map_figures import robot_map_figure
from sim.runner import run
from sim.scenario import load_scenario
from sim.timeline import write_timeline

HERE = Path(__file__).resolve().parent


def main() -> None:
    result = run(load_scenario("thesis-1"), seed=1)
    robot = result.robots[0]
    print(robot_map_figure(robot, result.robots, robot.global_map, "global", HERE / "thesis-1-rvr0-global-map.png"))
    print(write_timeline(result, HERE / "thesis-1-timeline.png"))


if __name__ == "__main__":
    main()
