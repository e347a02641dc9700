"""`graphslam map` on the shared real logs: the issue's accuracy and map-consistency figures.

Slow (tens of seconds each); skipped when ../shared/data is absent.
"""

from pathlib import Path

import pytest

from common.types import Odometry, Scan
from graphslam.metrics import absolute_trajectory_error
from graphslam.readers import open_log
from graphslam.trajectory import read_tum
from node.config import MapConfig
from node.offline import map_log
from occupancy import MapImage
from occupancy.grid import GridConfig, rasterise
from occupancy.metrics import stray_returns

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"

pytestmark = pytest.mark.slow


def need(name: str) -> Path:
    path = DATA / name
    if not path.exists():
        pytest.skip(f"{path} not present (shared data is not part of a fresh clone)")
    return path


def test_intel_semisynth_ate_within_six_centimetres(tmp_path):
    """0.057 m median of perturbed runs (benchmarks/bench_accuracy.py); the reference itself is ~2 cm per step off."""
    log = need("intel-semisynth.clf")
    summary = map_log(log, tmp_path, MapConfig(), progress=False)
    ate = absolute_trajectory_error(read_tum(DATA / "intel-semisynth.gt.tum"), read_tum(tmp_path / "trajectory.tum"))
    assert ate.pairs == 910
    assert ate.rmse <= 0.06
    assert summary["slam"]["loop_closures"]["accepted"] > 100


def test_acapulco_big_loops_are_closed(tmp_path):
    """Its loops drift beyond ICP's basin: only the correlative search with confirmation closes them
    (odometry alone 21 m, the engine before it 5.2 m)."""
    log = need("acapulco-semisynth.clf.gz")
    map_log(log, tmp_path, MapConfig(), progress=False)
    ate = absolute_trajectory_error(read_tum(DATA / "acapulco-semisynth.gt.tum"), read_tum(tmp_path / "trajectory.tum"))
    assert ate.rmse <= 0.2


def test_freiburg_campus_big_loops_are_closed_by_place_recognition(tmp_path):
    """1.75 km outdoors: before its big loops the pose is tens of metres off, beyond any search window, and
    only place recognition closes them (odometry alone 132 m, the engine without it 14 m). iSAM2 refused
    this log's graph at keyframe 452 before the solver recovery (issue 9)."""
    log = need("freiburg-campus-semisynth.clf.gz")
    summary = map_log(log, tmp_path, MapConfig(), progress=False)
    assert summary["slam"]["scans"] == 2008
    ate = absolute_trajectory_error(read_tum(DATA / "freiburg-campus-semisynth.gt.tum"), read_tum(tmp_path / "trajectory.tum"))
    assert ate.pairs == 2008
    assert ate.rmse <= 1.0
    assert summary["slam"]["loop_closures"]["recognised"] >= 2  # at least one confirmed pair
    # the log's wheels turn +0.235° per metre more than its ground truth (a fit of their increments)
    assert -0.30 < summary["slam"]["odometry_calibration"]["heading_drift_deg_per_m"] < -0.15


def test_mit_csail_map_is_far_more_consistent_than_raw_odometry(tmp_path):
    """Returns that land away from every wall mark doubled or bent walls; SLAM must halve them."""
    log = need("mit-csail.clf")
    map_log(log, tmp_path, MapConfig(), progress=False)
    items = list(open_log(log))
    scans = [i for i in items if isinstance(i, Scan)]
    odometry = [i.pose for i in items if isinstance(i, Odometry)]
    traj = read_tum(tmp_path / "trajectory.tum")
    slam = [traj.pose(i) for i in range(len(traj.stamps))]
    grid = GridConfig(max_usable_range=10.0)
    stray_slam = stray_returns(rasterise(slam, scans, grid), slam, scans, 10.0)
    stray_odom = stray_returns(rasterise(odometry, scans, grid), odometry, scans, 10.0)
    assert stray_slam < 0.5 * stray_odom
    assert MapImage.load(tmp_path / "map.yaml").width > 100


def test_scan_only_bag_keeps_every_scan(tmp_path):
    log = need("laser_scan_matcher_demo.bag")
    summary = map_log(log, tmp_path, MapConfig(), progress=False)
    assert summary["has_odometry"] is False
    assert summary["slam"]["scans"] == 360
    assert summary["slam"]["unconstrained_keyframes"] <= 2
