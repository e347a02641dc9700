"""Parameter sweeps: ``--sweep KEY=V1,V2,...`` specs and the grid of runs they span.

A sweep names a run-file key (dotted, like ``--set``) and its values, read as
one YAML flow list (``2,4,8`` are numbers, ``[rvr1],[rvr1,rvr2]`` two lists).
The grid is every scenario × every combination of the swept values × every
seed; a swept key that ``--set`` also gives takes the swept values. Every
value is validated against every scenario before any run starts, so a key that
does not exist or a value of the wrong type is a one-line error naming the key.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import yaml

from common.settings import deep_merge, nested
from sim.batch import Job
from sim.scenario import ScenarioError, load_scenario

#: A grid of at least this many runs asks for confirmation (or ``--yes``).
CONFIRM_RUNS = 100_000


class SweepError(ScenarioError):
    """A ``--sweep`` spec that cannot be parsed or whose values no scenario accepts."""


@dataclass(frozen=True)
class Sweep:
    key: str  # dotted run-file key, e.g. protocol.threshold
    values: tuple[Any, ...]


def parse_sweeps(specs: Sequence[str]) -> list[Sweep]:
    """``["protocol.threshold=2,4,8"]`` -> ``[Sweep("protocol.threshold", (2, 4, 8))]``."""
    sweeps: list[Sweep] = []
    for spec in specs:
        key, sep, text = spec.partition("=")
        key = key.strip()
        if not sep or not key:
            raise SweepError(f"--sweep {spec!r}: expected KEY=V1,V2,..., e.g. protocol.threshold=2,4,8")
        try:
            values = yaml.safe_load(f"[{text}]")
        except yaml.YAMLError:
            raise SweepError(f"--sweep {key}: {text!r} is not a comma-separated list of YAML values") from None
        if not values or any(v is None for v in values):
            raise SweepError(f"--sweep {key}: empty list of values (or an empty value) in {text!r}")
        if any(s.key == key for s in sweeps):
            raise SweepError(f"--sweep {key}: given twice")
        sweeps.append(Sweep(key, tuple(values)))
    return sweeps


def grid_size(scenarios: int, seeds: int, sweeps: Sequence[Sweep]) -> int:
    return scenarios * seeds * math.prod(len(s.values) for s in sweeps)


def points(sweeps: Sequence[Sweep]) -> list[dict[str, Any]]:
    """Every combination of the swept values, ``{key: value}`` in sweep order (``[{}]`` without sweeps)."""
    return [dict(zip((s.key for s in sweeps), combo)) for combo in itertools.product(*(s.values for s in sweeps))]


def point_overrides(point: dict[str, Any]) -> dict:
    """A point of the grid as nested run-file overrides."""
    merged: dict = {}
    for key, value in point.items():
        merged = deep_merge(merged, nested(key, value))
    return merged


def check_sweeps(run_files: Sequence[str], overrides: dict, sweeps: Sequence[Sweep]) -> None:
    """Every swept value alone, over ``overrides``, on every scenario; raises ``SweepError`` naming the key."""
    for run_file in run_files:
        for sweep in sweeps:
            for value in sweep.values:
                try:
                    load_scenario(run_file, deep_merge(overrides, point_overrides({sweep.key: value})))
                except ScenarioError as exc:
                    raise SweepError(f"--sweep {sweep.key}={value!r}: {exc}") from None


def sweep_jobs(run_files: Sequence[str], seeds: Sequence[int], overrides: dict, sweeps: Sequence[Sweep]) -> list[Job]:
    """The grid's jobs: scenario by scenario, point by point, seed by seed."""
    return [
        Job(run_file, seed, deep_merge(overrides, point_overrides(point)), point)
        for run_file in run_files
        for point in points(sweeps)
        for seed in seeds
    ]
