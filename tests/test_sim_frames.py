"""Simulated runs with ``protocol.frames: unknown``: robots find each other's frames and share maps in them."""

import math

import pytest

from sim.batch import Job, execute
from sim.frame_measures import FALSE_ROTATION, FALSE_TRANSLATION, summarise_frames
from sim.measures import measure
from sim.runner import run
from sim.scenario import load_scenario

SHORT = {"steps": 900}  # 90 s of thesis-1: every pair meets at least once


@pytest.fixture(scope="module")
def unknown_run():
    return run(load_scenario("thesis-1-unknown-frames", SHORT), seed=1)


def test_every_robot_maps_in_its_own_frame(unknown_run):
    for robot in unknown_run.robots:
        start = robot.estimate.poses[0]
        assert math.hypot(start[0], start[1]) < 0.05 and abs(start[2]) < 0.05  # it believes it starts at the origin
    assert len({round(r.frame_origin.y, 2) for r in unknown_run.robots}) == len(unknown_run.robots)


def test_peers_frames_are_confirmed_close_to_the_truth_and_their_maps_accepted(unknown_run):
    measures = measure(unknown_run)
    frames = summarise_frames(measures["robots"])
    assert frames["pairs_met"] >= 8
    assert frames["pairs_confirmed"] >= 0.5 * frames["pairs_met"]  # 62 %: pairs that met late had no time yet
    assert frames["false_confirmations"] == 0
    assert frames["median_error_m"] < 0.05 and frames["median_error_deg"] < 1.0
    assert sum(r["accepted"] for r in measures["robots"]) > 0
    # scored in the true frame: the global maps are as free-precise as the shared-frame runs' (about 0.99)
    precision = [r["global_vs_truth"]["free_precision"] for r in measures["robots"] if r["global_vs_truth"]]
    assert min(precision) > 0.95


def test_a_confirmation_off_by_more_than_the_limits_counts_as_false(unknown_run):
    measures = measure(unknown_run)
    robot = next(r for r in unknown_run.robots if r.protocol["frame_confirmations"])
    event = robot.protocol["frame_confirmations"][0]
    event["x"] += FALSE_TRANSLATION * 1.5  # the same run, with its first confirmation moved 0.3 m
    moved = measure(unknown_run)
    event["x"] -= FALSE_TRANSLATION * 1.5
    before = summarise_frames(measures["robots"])["false_confirmations"]
    assert summarise_frames(moved["robots"])["false_confirmations"] == before + 1
    assert FALSE_ROTATION == pytest.approx(math.radians(5.0))


def test_shared_frames_record_no_frame_measures(tmp_path):
    measures = execute(Job("thesis-1", 1, {"steps": 50}), tmp_path)
    assert all(r["frames"] is None for r in measures["robots"])
    assert summarise_frames(measures["robots"]) is None
