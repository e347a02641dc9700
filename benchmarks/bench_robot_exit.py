"""How fast a `graphslam robot` process ends after a fatal error (issue 10 asks for a non-zero exit within 10 s).

    python benchmarks/bench_robot_exit.py [--trials 3]

One robot on fake devices (`python -m hardware.fakes robot`) with its Zenoh
session, mapping; then a fault is injected into its main loop (the harness of
tests/hostile/test_hostile_robot.py: a ``MemoryError`` where the unbounded merge
raised one). ``crash``: the shutdown runs in order (final save, Zenoh closed).
``hang``: closing the transport never returns, so only the exit watchdog
(``hardware.fatal``, 5 s) ends the process. Printed per mode: the exit codes
and the seconds from the fault to the exit (min / median / max).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the test harness, shared rather than copied

from common.types import Pose2
from tests.robot_harness import (
    fake_robot,
    fault_prelude,
    free_port,
    graphslam,
    read_summary,
    robot_config,
    wait_for,
)


def trial(folder: Path, mode: str) -> tuple[int, float]:
    """One robot until it has mapped 20 scans, then the fault; returns (exit code, seconds to exit)."""
    pose = Pose2(2.0, -1.2, 0.0)
    fake = fake_robot(folder, 0, pose)
    config = robot_config(folder, 0, pose, [free_port(), free_port()], {"camera": {"detect_interval_s": 0.1}})
    trigger = folder / "trigger"
    robot = graphslam(folder / "robot.log", "robot", "--config", str(config), prelude=fault_prelude(trigger))
    try:
        wait_for(lambda: read_summary(folder / "out0")["runtime"]["scans"] >= 20, 60)
        started = time.monotonic()
        trigger.write_text(mode)  # the loop calls perceive every 0.1 s: the fault follows within that
        code = robot.wait(timeout=60)
        return code, time.monotonic() - started
    finally:
        for proc in (robot, fake):
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=3)
    args = parser.parse_args()
    print(f"{'mode':<6} {'exit codes':<12} {'s to exit: min':>15} {'median':>7} {'max':>6}")
    for mode in ("crash", "hang"):
        results = []
        for _ in range(args.trials):
            with tempfile.TemporaryDirectory() as tmp:
                results.append(trial(Path(tmp), mode))
        codes = ",".join(str(code) for code, _ in results)
        times = [t for _, t in results]
        print(f"{mode:<6} {codes:<12} {min(times):15.2f} {statistics.median(times):7.2f} {max(times):6.2f}")


if __name__ == "__main__":
    main()
