"""Scan insertion speed of ``occupancy.OccupancyGrid`` against a per-beam ``cv2.line`` baseline.

Two workloads, both ray cast in a synthetic rectangular room (no files needed):

* ``long``  – 361 beams over 180°, range_max 80 m, 3 % "no return" beams (like the
  MIT CSAIL log's FLASER scans), in a 16 m × 8 m room: the final map of ``graphslam map``;
* ``short`` – 505 beams over 360° cut at a 0.4 m usable range: the simulator's local maps.

The baseline does the same job with one ``cv2.line`` call per beam on a per-scan
mask (free once per scan, endpoint cells excluded, hits not cleared, clamped
log-odds), so the trinary maps can be compared cell by cell.

    python benchmarks/bench_grid.py [--scans 2000] [--resolution 0.05] [--repeat 3]
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import numpy as np

from common.types import Pose2, Scan
from occupancy import GridConfig, OccupancyGrid


def logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def room_ranges(pose: Pose2, angles: np.ndarray, half_w: float, half_h: float) -> np.ndarray:
    """Ranges from ``pose`` to the walls of the room |x| ≤ half_w, |y| ≤ half_h."""
    c, s = np.cos(pose.theta + angles), np.sin(pose.theta + angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (half_w - pose.x) / c, np.where(c < 0, (-half_w - pose.x) / c, np.inf))
        ty = np.where(s > 0, (half_h - pose.y) / s, np.where(s < 0, (-half_h - pose.y) / s, np.inf))
    return np.minimum(tx, ty)


def make_workload(kind: str, count: int, rng: np.random.Generator) -> tuple[list[Pose2], list[Scan], GridConfig, float]:
    if kind == "long":
        beams, fov, range_max, usable, half_w, half_h, no_return = 361, math.pi, 81.91, None, 8.0, 4.0, 0.03
    else:
        beams, fov, range_max, usable, half_w, half_h, no_return = 505, 2 * math.pi, 8.0, 0.4, 2.0, 2.0, 0.0
    angle_min, increment = -fov / 2, fov / (beams - 1 if fov < 2 * math.pi else beams)
    angles = angle_min + increment * np.arange(beams)
    poses, scans = [], []
    for _ in range(count):
        pose = Pose2(rng.uniform(-0.8, 0.8) * half_w, rng.uniform(-0.8, 0.8) * half_h, rng.uniform(-math.pi, math.pi))
        ranges = room_ranges(pose, angles, half_w, half_h) + rng.normal(0.0, 0.01, beams)
        ranges[rng.random(beams) < no_return] = range_max
        poses.append(pose)
        scans.append(Scan(0.0, ranges, angle_min, increment, 0.05, range_max))
    return poses, scans, GridConfig(max_usable_range=usable), (half_w + 1.0, half_h + 1.0)


class LinePerBeamGrid:
    """The naive baseline: a fixed array, one ``cv2.line`` per beam into a per-scan window mask."""

    def __init__(self, config: GridConfig, half_w: float, half_h: float) -> None:
        self.res = config.resolution
        self.usable = config.max_usable_range
        self.l_hit, self.l_miss = logit(config.p_hit), logit(config.p_miss)
        self.l_min, self.l_max = logit(config.clamp_min), logit(config.clamp_max)
        self.x0, self.y0 = -half_w, -half_h
        self.log_odds = np.zeros((int(2 * half_h / self.res) + 1, int(2 * half_w / self.res) + 1), np.float32)

    def insert_scan(self, pose: Pose2, scan: Scan) -> None:
        max_range = self.usable if self.usable is not None else scan.range_max
        ok = scan.valid_mask()
        r = scan.ranges[ok]
        hit = r < max_range
        r = np.minimum(r, max_range)
        a = pose.theta + scan.angles[ok]
        ox, oy = int((pose.x - self.x0) / self.res), int((pose.y - self.y0) / self.res)
        ex = ((pose.x + r * np.cos(a) - self.x0) / self.res).astype(int)
        ey = ((pose.y + r * np.sin(a) - self.y0) / self.res).astype(int)
        c0, r0 = min(ex.min(), ox), min(ey.min(), oy)
        mask = np.zeros((max(ey.max(), oy) - r0 + 1, max(ex.max(), ox) - c0 + 1), np.uint8)
        for x, y in zip(ex, ey):
            cv2.line(mask, (ox - c0, oy - r0), (int(x) - c0, int(y) - r0), 1)
        mask[ey - r0, ex - c0] = 0
        window = self.log_odds[r0 : r0 + mask.shape[0], c0 : c0 + mask.shape[1]]
        free = mask == 1
        window[free] = np.maximum(window[free] + self.l_miss, self.l_min)
        cells = np.unique(np.column_stack((ey[hit] - r0, ex[hit] - c0)), axis=0)
        window[cells[:, 0], cells[:, 1]] = np.minimum(window[cells[:, 0], cells[:, 1]] + self.l_hit, self.l_max)

    def trinary(self, config: GridConfig) -> np.ndarray:
        out = np.full(self.log_odds.shape, 205, np.uint8)
        out[self.log_odds > logit(config.occupied_thresh)] = 0
        out[self.log_odds < logit(config.free_thresh)] = 254
        return out[::-1]  # row 0 = max y, as map_server


def run(kind: str, count: int, resolution: float, repeat: int, rng: np.random.Generator) -> None:
    poses, scans, config, (half_w, half_h) = make_workload(kind, count, rng)
    config = config.model_copy(update={"resolution": resolution})
    ours = naive = math.inf
    for _ in range(repeat):  # best of ``repeat``: the machine is shared
        grid = OccupancyGrid(config)
        t0 = time.perf_counter()
        for pose, scan in zip(poses, scans):
            grid.insert_scan(pose, scan)
        ours = min(ours, time.perf_counter() - t0)
        baseline = LinePerBeamGrid(config, half_w, half_h)
        t0 = time.perf_counter()
        for pose, scan in zip(poses, scans):
            baseline.insert_scan(pose, scan)
        naive = min(naive, time.perf_counter() - t0)

    bounds = (
        baseline.x0,
        baseline.y0,
        baseline.x0 + baseline.log_odds.shape[1] * resolution,
        baseline.y0 + baseline.log_odds.shape[0] * resolution,
    )
    a = grid.to_map_image(bounds).pixels[: baseline.log_odds.shape[0], : baseline.log_odds.shape[1]]
    b = baseline.trinary(config)
    known = (a != 205) | (b != 205)
    agreement = float((a[known] == b[known]).mean()) if known.any() else 1.0
    usable = [np.minimum(s.ranges[s.valid_mask()], config.max_usable_range or np.inf) for s in scans]
    print(
        f"{kind:5s}  {count:5d} scans × {len(scans[0].ranges)} beams  mean ray {np.mean(np.concatenate(usable)):5.2f} m  "
        f"ours {count / ours:8.0f} scans/s ({ours:6.3f} s)  cv2.line per beam {count / naive:7.0f} scans/s  "
        f"speed-up {naive / ours:5.1f}×  trinary agreement {100 * agreement:5.1f} %"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=2000)
    parser.add_argument("--resolution", type=float, default=0.05)
    parser.add_argument("--repeat", type=int, default=3, help="report the best of this many runs")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    for kind in ("long", "short"):
        run(kind, args.scans, args.resolution, args.repeat, rng)


if __name__ == "__main__":
    main()
