"""What a run's figures cost: the frame recorder during the run, and the figures written after it.

Run: ``python benchmarks/bench_figures.py [--scenario thesis-1] [--repeats 2]``.

Runs the scenario (seed 1) alternately without and with ``--animate``'s frame
recorder and prints the CPU seconds of each (the tables come from the run, the
figures are drawn after it), then the CPU and wall seconds of writing each kind
of figure for that run. On a shared machine compare CPU seconds: wall time
also counts the other processes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from sim.animation import FrameRecorder, frame_interval, write_animation
from sim.consensus import equal_merge
from sim.figures import consensus_figure, global_figure
from sim.map_figures import write_map_figures
from sim.runner import run
from sim.scenario import load_scenario
from sim.timeline import write_timeline


def timed(action) -> tuple[object, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    value = action()
    return value, time.process_time() - cpu, time.perf_counter() - wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="thesis-1")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    cpu = {"off": [], "on": []}
    for _ in range(args.repeats):
        for mode in ("off", "on"):
            frames = FrameRecorder(frame_interval(scenario.duration)) if mode == "on" else None
            result = run(scenario, 1, frames=frames)
            cpu[mode].append(result.cpu_time)
    off, on = min(cpu["off"]), min(cpu["on"])
    print(f"{args.scenario} seed 1, best of {args.repeats}: run CPU {off:.2f} s without frames, {on:.2f} s with "
          f"{len(frames.frames)} frames ({100 * (on - off) / off:+.1f} %)")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        local_maps = [r.local_map for r in result.robots if r.local_map is not None]
        kinds = {
            "thesis-palette figures": lambda: (
                [global_figure(r.global_map, out / f"{r.name}_global.png") for r in result.robots if r.global_map],
                consensus_figure(local_maps, out / "merged_local.png"), equal_merge(local_maps),
            ),
            "map-style figures (local, global, truth)": lambda: write_map_figures(result, out),
            "exchange timeline": lambda: write_timeline(result, out / "timeline.png"),
            "animation (GIF)": lambda: write_animation(result, frames.frames, out / "animation.gif"),
        }
        for kind, action in kinds.items():
            _, cpu_s, wall_s = timed(action)
            print(f"  {kind:42s} CPU {cpu_s:6.2f} s   wall {wall_s:6.2f} s")
        print(f"  animation size: {(out / 'animation.gif').stat().st_size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
