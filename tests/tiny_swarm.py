"""A tiny run file for the simulator tests: a 2.4 × 1.4 m room where the robots keep meeting."""

from __future__ import annotations

from pathlib import Path

import yaml

from sim.scenario import Scenario, load_scenario


def tiny_run_file(folder: Path, robots: int = 2, steps: int = 300, **sections) -> Path:
    data = {
        "name": "tiny",
        "arena": {"rooms": [{"kind": "rectangle", "centre": [0.0, 0.0], "size": [2.4, 1.4]}]},
        "robots": [{"pose": [-0.6 + 1.2 * i / max(robots - 1, 1), 0.2 * (i % 2), 0.0]} for i in range(robots)],
        "steps": steps,
        "grid": {"resolution": 0.05, "max_usable_range": 0.4},
        "swarm": {"publish_interval": 2.0, "slam_every": 5},
    }
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value}
    path = folder / "tiny.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def tiny_spec(folder: Path, **kwargs) -> Scenario:
    return load_scenario(tiny_run_file(folder, **kwargs))
