"""Frame-alignment figures (issue 11): the cost of the parts, and the targets on a simulated swarm.

1. Time per ``FrameAligner.add_sighting`` (solves included) and per GTSAM solve by number of
   sightings; ``match_maps`` on thesis-sized maps (0.05 m cells) with and without a prior.
2. A scenario (``thesis-1`` by default) run by ``sim.world`` with its camera's noisy sightings:
   every robot keeps its own frame (its start pose), shares its pose in that frame at 2 Hz and
   feeds its sightings to its own aligner; every 2 s a robot that sees another sends it its map.
   The maps, in each robot's frame, are the true arena where the robot came within the lidar's
   usable range (``--maps explored``: growing maps without SLAM errors), the whole true arena
   (``--maps truth``) or none (``--maps none``: sightings alone). Own poses are the true ones or the wheel
   odometry's (``--poses odometry``: drifting). Printed per run: ordered pairs that met, confirmed,
   false confirmations (error > 0.2 m or 5°) and the frame errors of the confirmed ones.

    python benchmarks/bench_frames.py [--scenario thesis-1] [--seeds 1-3] [--poses truth|odometry] [--maps explored|truth|none]
                                      [--misidentify 0.05] [--skip-parts]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from common.types import Pose2, wrap_angle
from exchange.frame_solver import Correspondence, solve_frame
from exchange.frames import FrameAligner, FrameAlignmentConfig
from occupancy import UNKNOWN, MapImage
from occupancy.map_matching import MapMatchConfig, match_maps
from occupancy.transform import transform_map
from sim.scenario import load_scenario
from sim.world import World

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import test_frames as geometry  # (the tests' peer path and camera model)

RESOLUTION = 0.05
POSE_PERIOD = 0.5  # pose messages at 2 Hz
MAP_PERIOD = 2.0  # the protocol's map_update_interval
FALSE_XY, FALSE_THETA = 0.2, math.radians(5.0)


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def bench_parts(repeats: int) -> None:
    aligner = FrameAligner()
    t = time.perf_counter()
    geometry.drive(aligner, 60.0, rng=np.random.default_rng(0), sigmas=(0.02, 0.02))
    calls = aligner.stats()["sightings_received"]
    print(f"add_sighting (pose messages and solves included): {1e6 * (time.perf_counter() - t) / calls:.0f} µs per sighting over {calls}")
    rng = np.random.default_rng(1)
    for n in (10, 50, 200):
        pairs = []
        for k in range(n):
            q = np.array([0.02 * k, 0.3 * math.sin(0.05 * k)])
            seen = geometry.TRUE.transform_points(q[None])[0] + rng.normal(0.0, 0.03, 2)
            pairs.append(Correspondence(float(k), q, seen, np.eye(2) * 0.03**2))
        print(f"solve_frame, {n:3d} sightings: {median_ms(lambda p=pairs: solve_frame(p, 'cauchy', 2.0, 13.8), repeats):.1f} ms")
    scenario = load_scenario("thesis-1")
    config = MapMatchConfig()
    for name, arena in (("hexagon", scenario.build_arena()), ("hexagon + obstacles", load_scenario("thesis-3").build_arena())):
        reference = arena.truth_map(RESOLUTION)
        truth = Pose2(0.37, -0.22, 0.6)
        moving = transform_map(reference, truth.inverse())
        prior = Pose2(truth.x + 0.05, truth.y - 0.05, truth.theta + math.radians(2.0))
        size = f"{reference.width}x{reference.height} vs {moving.width}x{moving.height}"
        without = median_ms(lambda r=reference, m=moving: match_maps(r, m, None, config), max(3, repeats // 4))
        within = median_ms(lambda r=reference, m=moving, p=prior: match_maps(r, m, p, config), repeats)
        result = match_maps(reference, moving, None, config).reason
        print(f"match_maps {name} ({size} cells): no prior {without:.0f} ms ({result}), prior ±0.3 m ±5° {within:.0f} ms")


def run(scenario_name: str, seed: int, poses: str, maps: str, misidentify: float = 0.0) -> dict:
    scenario = load_scenario(scenario_name, {"camera": {"misidentify": misidentify}})
    world = World(scenario, seed)
    n = len(scenario.robots)
    starts = [world.initial_pose(i) for i in range(n)]
    truth_map = world.arena.truth_map(RESOLUTION)
    explored = Explored(truth_map, starts, scenario.grid.max_usable_range)
    own_maps = [transform_map(truth_map, s.inverse()) for s in starts] if maps == "truth" else [None] * n
    aligners = [FrameAligner(FrameAlignmentConfig()) for _ in range(n)]
    met: set[tuple[int, int]] = set()
    busy = 0.0
    pose_every, map_every = round(POSE_PERIOD / scenario.dt), round(MAP_PERIOD / scenario.dt)
    for step in world.run():
        own = {o.robot_id: starts[o.robot_id].inverse().compose(_pose(world, o, poses)) for o in step.observations}
        for i in own:
            explored.visit(i, world.true_pose(i))
        if maps == "explored" and step.step % map_every == 0:
            own_maps = [explored.local_map(i) for i in range(n)]
        t = time.perf_counter()
        if step.step % pose_every == 0:
            for i, p in own.items():
                for j in own:
                    if j != i:
                        aligners[j].add_peer_pose(i, step.stamp, p)
        for o in step.observations:
            for s in o.sightings:
                met.add((o.robot_id, s.robot_id))
                aligners[o.robot_id].add_sighting(s, own[o.robot_id])
            if step.step % map_every == 0:
                for j in o.sees:  # o's robot sees j: it publishes its map, j receives it
                    aligners[j].check_map(o.robot_id, own_maps[o.robot_id] or truth_map, own_maps[j], step.stamp)
        busy += time.perf_counter() - t
    errors, false, confirmed, unconfirmed = [], 0, 0, Counter()
    for i, j in met:
        frame = aligners[i].frame(j)
        if frame is None:
            peer = aligners[i].stats()["peers"][str(j)]
            unconfirmed[f"{peer['status']}: {peer['why'] or 'no map judged it yet'}"] += 1
            continue
        confirmed += 1
        true = starts[i].inverse().compose(starts[j])
        exy, eth = math.hypot(frame.x - true.x, frame.y - true.y), abs(wrap_angle(frame.theta - true.theta))
        errors.append((exy, eth))
        false += exy > FALSE_XY or eth > FALSE_THETA
    totals = [a.stats() for a in aligners]
    return {
        "met": len(met),
        "confirmed": confirmed,
        "false": false,
        "errors": errors,
        "unconfirmed": dict(unconfirmed),
        "withdrawals": sum(s["withdrawals"] for s in totals),
        "outliers": sum(s["outliers"] for s in totals),
        "refined": sum(p["refined"] for s in totals for p in s["peers"].values()),
        "ms_per_robot_step": 1e3 * busy / (world.steps_done * n),
    }


class Explored:
    """Each robot's local map as the true arena where it came within the lidar's usable range,
    in its own frame: a SLAM map without SLAM errors, growing as the robot explores."""

    def __init__(self, truth: MapImage, starts: list[Pose2], reach: float) -> None:
        self.truth, self.starts = truth, starts
        self.masks = [np.zeros(truth.pixels.shape, np.uint8) for _ in starts]
        self.radius = math.ceil(reach / truth.resolution)

    def visit(self, robot: int, pose: Pose2) -> None:
        row, col = self.truth.world_to_cell(pose.x, pose.y)
        cv2.circle(self.masks[robot], (int(col), int(row)), self.radius, 1, -1)

    def local_map(self, robot: int) -> MapImage:
        pixels = np.where(self.masks[robot] > 0, self.truth.pixels, UNKNOWN).astype(np.uint8)
        seen = MapImage(pixels, self.truth.resolution, self.truth.origin_x, self.truth.origin_y)
        return transform_map(seen, self.starts[robot].inverse())


def _pose(world: World, observation, poses: str) -> Pose2:
    return world.true_pose(observation.robot_id) if poses == "truth" else observation.odometry.pose


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="thesis-1")
    parser.add_argument("--seeds", default="1")
    parser.add_argument("--poses", choices=("truth", "odometry"), default="odometry")
    parser.add_argument("--maps", choices=("explored", "truth", "none"), default="explored")
    parser.add_argument("--misidentify", type=float, default=0.0, help="share of sightings naming a wrong robot")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--skip-parts", action="store_true")
    args = parser.parse_args()
    if not args.skip_parts:
        bench_parts(args.repeats)
    all_errors, met, confirmed, false = [], 0, 0, 0
    for seed in _seeds(args.seeds):
        r = run(args.scenario, seed, args.poses, args.maps, args.misidentify)
        all_errors += r["errors"]
        met, confirmed, false = met + r["met"], confirmed + r["confirmed"], false + r["false"]
        med = _medians(r["errors"])
        print(
            f"{args.scenario} seed {seed} (poses {args.poses}, maps {args.maps}, misidentify {args.misidentify}): {r['confirmed']}/{r['met']} pairs that met confirmed, "
            f"{r['false']} false, {r['refined']} refined by maps, median error {med}, "
            f"{r['withdrawals']} withdrawals, {r['outliers']} outlier sightings, {r['ms_per_robot_step']:.2f} ms per robot-step"
            + (f"; not confirmed: {r['unconfirmed']}" if r["unconfirmed"] else "")
        )
    share = confirmed / met if met else math.nan
    worst = (max(e[0] for e in all_errors), math.degrees(max(e[1] for e in all_errors))) if all_errors else (math.nan, math.nan)
    print(f"overall: {confirmed}/{met} = {100 * share:.0f} % confirmed, {false} false, median {_medians(all_errors)}, worst {worst[0]:.3f} m / {worst[1]:.2f}°")


def _medians(errors: list[tuple[float, float]]) -> str:
    if not errors:
        return "n/a"
    return f"{statistics.median(e[0] for e in errors):.3f} m / {math.degrees(statistics.median(e[1] for e in errors)):.2f}°"


if __name__ == "__main__":
    main()
