"""What `--serve` costs when nobody is watching: the simulation with and without the live view, in one run.

Run: ``python benchmarks/bench_serve.py [--scenario thesis-1] [--seed 1] [--repeats 5] [--idle-s 10] [--watched]``.

The same scenario and seed run alternately without and with a ``LiveView``
serving on loopback (no client), ``--repeats`` times each; it prints every
run's wall and CPU seconds, the medians and the ratio served / plain (the
budget is 5 %). ``--watched`` adds runs with a client polling like the page
(the state and every new map PNG once a second), for what watching costs: an
upper bound, as that client runs in this process and its CPU counts too.

Then the robot's side: the CPU the idle server thread takes over ``--idle-s``
seconds and what ``RunFeed.update`` (called every pass of the robot loop,
about 20 per second) costs, both as a share of one core (the budget is 1 %).
On a shared machine compare the CPU columns: wall time also counts the other
processes.
"""

from __future__ import annotations

import argparse
import json
import statistics
import threading
import time
import urllib.request

from node.live_state import RunFeed
from node.live_view import LiveView
from sim.runner import run
from sim.scenario import load_scenario

ROBOT_LOOP_HZ = 20  # hardware.runtime steps with a 50 ms scan timeout


def timed_run(scenario, seed: int, mode: str) -> tuple[float, float]:
    """Wall and CPU seconds of one run; ``mode`` is ``plain``, ``served`` (nobody watching) or ``watched``."""
    view = LiveView().start() if mode != "plain" else None
    stop = threading.Event()
    if mode == "watched":
        threading.Thread(target=_watch, args=(view.url, stop), daemon=True).start()
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        run(scenario, seed, view=view)
        return time.perf_counter() - wall, time.process_time() - cpu
    finally:
        stop.set()
        if view is not None:
            view.close(linger_s=0.0)


def _watch(url: str, stop: threading.Event) -> None:
    """What the page does: the state, then every map whose URL changed, once a second."""
    seen: set[str] = set()
    while not stop.wait(1.0):
        with urllib.request.urlopen(url + "state.json") as response:
            state = json.load(response)
        for run_state in state["runs"]:
            for robot in run_state["robots"]:
                for path in robot["maps"].values():
                    if path is not None and path not in seen:
                        seen.add(path)
                        urllib.request.urlopen(url + path).read()


def idle_server_share(seconds: float) -> float:
    """CPU share of one core taken by this process while only an idle view runs."""
    view = LiveView().start()
    try:
        cpu, wall = time.process_time(), time.perf_counter()
        time.sleep(seconds)
        return (time.process_time() - cpu) / (time.perf_counter() - wall)
    finally:
        view.close()


def update_cost_s(calls: int = 200_000) -> float:
    """Seconds per ``RunFeed.update`` with nobody watching."""
    with LiveView() as view:
        feed = RunFeed(view, "bench", [], [])
        started = time.perf_counter()
        for i in range(calls):
            feed.update(i, float(i))
        return (time.perf_counter() - started) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="thesis-1")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--idle-s", type=float, default=10.0)
    parser.add_argument("--watched", action="store_true", help="also runs with a client polling like the page")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    timed_run(scenario, args.seed, "plain")  # warm-up: imports, caches
    modes = ["plain", "served"] + (["watched"] if args.watched else [])
    times: dict[str, list[tuple[float, float]]] = {mode: [] for mode in modes}
    print(f"{args.scenario}, seed {args.seed}, {scenario.steps} steps, alternating, {args.repeats} repeats each")
    print(f"{'':4s} {'mode':8s} {'wall s':>8s} {'CPU s':>8s}")
    for i in range(args.repeats):
        for mode in (modes if i % 2 == 0 else modes[::-1]):
            wall, cpu = timed_run(scenario, args.seed, mode)
            times[mode].append((wall, cpu))
            print(f"{i + 1:4d} {mode:8s} {wall:8.2f} {cpu:8.2f}")
    medians = {mode: [statistics.median(t[k] for t in runs) for k in (0, 1)] for mode, runs in times.items()}
    for mode in modes[1:]:
        for k, what in enumerate(("wall", "CPU")):
            ratio = medians[mode][k] / medians["plain"][k]
            print(f"median {what:4s}: plain {medians['plain'][k]:.2f} s, {mode} {medians[mode][k]:.2f} s, "
                  f"ratio {ratio:.3f} ({100 * (ratio - 1):+.1f} %{'; budget +5 %' if mode == 'served' else ''})")
    idle = idle_server_share(args.idle_s)
    update = update_cost_s()
    print(f"idle server thread: {100 * idle:.3f} % of a core over {args.idle_s:g} s")
    print(f"RunFeed.update, nobody watching: {1e9 * update:.0f} ns a call = "
          f"{100 * update * ROBOT_LOOP_HZ:.5f} % of a core at {ROBOT_LOOP_HZ} robot-loop passes/s "
          f"(with the idle server: {100 * (idle + update * ROBOT_LOOP_HZ):.3f} %; budget 1 %)")


if __name__ == "__main__":
    main()
