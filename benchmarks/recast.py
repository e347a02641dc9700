"""A log whose scans agree with its reference: each scan cast anew at the reference pose.

    python benchmarks/recast.py LOG [--out DIR] [--resolution 0.05] [--sigma 0.01] [--seed 0]

The shared semi-synthetic logs pair real scans with a "corrected" reference that
disagrees with them by 1.5–3 cm per step (docs/accuracy.md, "What bounds the
accuracy"), so no engine can follow both. This writes ``DIR/<name>.clf.gz`` and a
copy of ``<name>.gt.tum`` beside it: the same odometry, stamps and beams, but every
scan cast at its reference pose into the occupancy map that the real scans draw
at those poses, plus Gaussian range noise. In that world the reference is exact,
and what is left of the engine's error against it is the engine's own (the odometry
is still the log's). ``bench_accuracy.py --scans recast`` runs the benchmark on
these copies.

The map keeps what stays put (walls, furniture; a person who walked through is
cleared by the rays of other scans); a beam returns where it first enters an
occupied cell, within ``MAX_RANGE``. Beams that meet nothing, or that no scan saw a
wall for (glass, open ground), have no return.
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import math
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from common.types import Odometry, Pose2, Scan
from graphslam.odometry import OdometryBuffer
from graphslam.readers import LogError, open_log
from graphslam.trajectory import TrajectoryError, read_tum
from occupancy.grid import GridConfig, OccupancyGrid
from occupancy.map_image import OCCUPIED, MapImage
from sim.record import carmen_odom, carmen_rawlaser

MAX_RANGE = 30.0
"""Beams are cast this far and the map is drawn from returns this near: the engine's registration and its
maps use no return beyond 30 m by default."""

_CHUNK = 4.0  # metres of a beam sampled at a time: most beams indoors end within the first chunk


def _stem(log: Path) -> str:
    """``log``'s path without ``.clf`` or ``.clf.gz``."""
    return str(log).removesuffix(".gz").removesuffix(".clf")


def ground_truth(log: Path) -> Path:
    return Path(_stem(log) + ".gt.tum")


def reference_poses(gt: Path, stamps: list[float]) -> list[Pose2]:
    """The reference interpolated at ``stamps``, which must lie within its span."""
    reference = read_tum(gt)
    outside = sum(not reference.stamps[0] - 1e-6 <= s <= reference.stamps[-1] + 1e-6 for s in stamps)
    if outside:
        raise ValueError(f"{gt.name}: {outside} of {len(stamps)} scans lie outside the reference's time span")
    buffer = OdometryBuffer(max_samples=len(reference.stamps) + 1)
    for stamp, pose in reference.pairs():
        buffer.add(Odometry(stamp, pose))
    return [buffer.pose_at(s) for s in stamps]


def dominant_direction(poses: list[Pose2]) -> float:
    """The direction (modulo 90 degrees) the path between ``poses`` mostly follows, weighted by length: in a
    building, that of its corridors and walls."""
    xy = np.array([(p.x, p.y) for p in poses]).reshape(-1, 2)
    step = np.diff(xy, axis=0)
    weights = np.hypot(step[:, 0], step[:, 1])
    angle = np.arctan2(step[:, 1], step[:, 0])
    return float(np.angle(np.sum(weights * np.exp(4j * angle)))) / 4.0


def draw_map(scans: list[Scan], poses: list[Pose2], resolution: float) -> MapImage:
    """The trinary occupancy map of ``scans`` at ``poses``."""
    grid = OccupancyGrid(GridConfig(resolution=resolution, max_usable_range=MAX_RANGE))
    for pose, scan in zip(poses, scans):
        grid.insert_scan(pose, scan)
    return grid.to_map_image()


class Caster:
    """Beams cast into ``image``, whose occupied cells are found once (a campus-sized map takes 8 ms)."""

    def __init__(self, image: MapImage) -> None:
        self.image = image
        self._occupied = image.pixels == OCCUPIED

    def cast(self, pose: Pose2, angles: np.ndarray, max_range: float = MAX_RANGE) -> np.ndarray:
        """Range of each beam (bearings ``angles`` in the sensor frame) from ``pose`` to where it first enters
        an occupied cell; ``inf`` when it meets none within ``max_range``.

        Each beam is sampled every quarter cell; the first occupied sample's cell is then entered exactly
        (the slab test of its square), so a wall is at the same place from every pose.
        """
        image, occupied = self.image, self._occupied
        res = image.resolution
        step = res / 4.0
        bearing = pose.theta + np.asarray(angles, dtype=float)
        dx, dy = np.cos(bearing), np.sin(bearing)
        ranges = np.full(len(bearing), np.inf)
        todo = np.arange(len(bearing))
        start = 0.0
        while len(todo) and start + step <= max_range:
            s = np.arange(start + step, min(start + _CHUNK, max_range) + 1e-9, step)
            xs = pose.x + dx[todo, None] * s[None, :]
            ys = pose.y + dy[todo, None] * s[None, :]
            row, col = image.world_to_cell(xs, ys)
            inside = (row >= 0) & (row < image.height) & (col >= 0) & (col < image.width)
            hit = inside & occupied[np.clip(row, 0, image.height - 1), np.clip(col, 0, image.width - 1)]
            found = hit.any(axis=1)
            first = hit.argmax(axis=1)[found]
            beams = todo[found]
            r, c = row[found, first], col[found, first]
            x0 = image.origin_x + c * res
            y0 = image.origin_y + (image.height - 1 - r) * res
            ranges[beams] = np.maximum(_entry(pose.x, x0, res, dx[beams]), _entry(pose.y, y0, res, dy[beams]))
            todo = todo[~found]
            start = s[-1]
        ranges[ranges > max_range] = np.inf
        return ranges


def _entry(origin: float, low: np.ndarray, size: float, direction: np.ndarray) -> np.ndarray:
    """Where rays from ``origin`` along ``direction`` enter the slab [low, low + size] (-inf: parallel to it)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (low - origin) / direction, (low + size - origin) / direction
    return np.where(np.abs(direction) > 1e-12, np.minimum(t0, t1), -np.inf)


def recast(log: Path, out_dir: Path, resolution: float = 0.05, sigma: float = 0.01, seed: int = 0) -> Path:
    """Write the recast copy of ``log`` (and its reference) into ``out_dir``; returns the log's path.

    A copy made before from the same log and reference, with the same settings and this same ``recast.py``,
    is kept: its first line says what it was made from. A new copy replaces the old one only once written."""
    gt = ground_truth(log)
    target = out_dir / f"{Path(_stem(log)).name}.clf.gz"
    made_from = ", ".join(
        [f"{p.name} {p.stat().st_size} B {p.stat().st_mtime_ns} ns" for p in (log, gt)]
        + [f"{resolution} m cells, {sigma} m noise, seed {seed}", hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:12]]
    )
    header = f"# scans cast at the reference poses by benchmarks/recast.py from {made_from}"
    if _first_line(target) == header and (out_dir / gt.name).exists():
        return target
    items = list(open_log(log))
    scans = [item for item in items if isinstance(item, Scan)]
    poses = reference_poses(gt, [scan.stamp for scan in scans])
    # the map is drawn in a frame whose axes follow the building's: a wall at a small angle to the cells
    # would become a staircase, whose steps (every 0.5 m for 5 cm cells at 5 degrees) are a texture along
    # the wall that the real wall lacks, and which aliases matches along a corridor
    turn = Pose2(0.0, 0.0, -dominant_direction(poses))
    poses = [turn.compose(p) for p in poses]
    image = draw_map(scans, poses, resolution)
    rng = np.random.default_rng(seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(gt, out_dir / gt.name)
    partial = target.with_name(f".{target.name}.{os.getpid()}")  # never a half-written copy under the name
    with gzip.open(partial, "wt") as f:
        f.write(header + "\n")
        for line in _lines(items, iter(poses), Caster(image), rng, sigma):
            f.write(line + "\n")
    os.replace(partial, target)
    return target


def _first_line(path: Path) -> str | None:
    try:
        with gzip.open(path, "rt") as f:
            return f.readline().rstrip("\n")
    except (OSError, EOFError):
        return None


def _lines(items: list, poses: Iterator[Pose2], caster: Caster, rng: np.random.Generator, sigma: float) -> Iterator[str]:
    for item in items:
        if isinstance(item, Odometry):
            yield carmen_odom(item)
            continue
        ranges = caster.cast(next(poses), item.angles, min(MAX_RANGE, item.range_max))
        ranges = ranges + rng.normal(0.0, sigma, len(ranges))
        ranges[~(ranges >= item.range_min)] = np.inf  # too near, or no return (inf stays inf)
        yield carmen_rawlaser(Scan(item.stamp, ranges, item.angle_min, item.angle_increment, item.range_min, item.range_max))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", type=Path)
    parser.add_argument("--out", type=Path, default=Path("out/recast"))
    parser.add_argument("--resolution", type=float, default=0.05, help="cell size of the map the scans are cast in [m]")
    parser.add_argument("--sigma", type=float, default=0.01, help="Gaussian range noise [m]")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if not ground_truth(args.log).exists():
        raise SystemExit(f"{args.log}: no reference {ground_truth(args.log).name} beside it")
    try:
        print(recast(args.log, args.out, args.resolution, args.sigma, args.seed))
    except (LogError, TrajectoryError, ValueError) as exc:
        raise SystemExit(f"recast: {exc}") from None


if __name__ == "__main__":
    main()
