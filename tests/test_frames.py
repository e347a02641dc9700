"""A peer's frame from sightings (GTSAM), confirmed by map matching, withdrawn when its maps collapse."""

import json
import math

import numpy as np
import pytest

from common.geometry import rectangle, regular_polygon
from common.pose_history import PoseHistory
from common.types import Pose2, Sighting, wrap_angle
from exchange.frames import FrameAligner, FrameAlignmentConfig
from occupancy import FREE, OCCUPIED, MapImage
from occupancy.transform import transform_map
from sim.arena import Arena

PEER, OTHER = 3, 4
TRUE = Pose2(0.8, -1.1, 2.3)  # the peer's frame origin in ours
OWN = Pose2(0.3, -0.5, 0.4)  # where we stand, our frame
#: Long enough in view (1.5 m of a curving path) for the default noise model to trust the rotation.
SEEN_FOR = 10.0
MESSAGE_PERIOD = 0.5  # pose messages at 2 Hz
SIGHTING_PERIOD = 0.1


def peer_path(t: float) -> Pose2:
    """The peer drives at 0.15 m/s along a gentle curve, in its own frame."""
    return Pose2(0.15 * t, 0.3 * math.sin(0.3 * t), math.atan2(0.09 * math.cos(0.3 * t), 0.15))


def other_path(t: float) -> Pose2:
    """Another robot, somewhere else (its frame is ours shifted), for wrong-identity sightings."""
    return Pose2(-0.6 + 0.1 * t, 0.9, 0.0)


def sighting_of(world_xy, t: float, robot_id, rng=None, range_sigma=0.0, bearing_sigma=0.0) -> Sighting:
    rel = OWN.inverse().transform_points(np.asarray(world_xy, float)[None])[0]
    r, b = math.hypot(*rel), math.atan2(rel[1], rel[0])
    if rng is not None:
        r, b = r + rng.normal(0.0, range_sigma), b + rng.normal(0.0, bearing_sigma)
    return Sighting(t, robot_id, r, b)


def seen_peer(t: float) -> np.ndarray:
    p = TRUE.compose(peer_path(t))
    return np.array([p.x, p.y])


def drive(aligner: FrameAligner, seconds: float, start: float = 0.0, rng=None, sigmas=(0.0, 0.0), replay: float = 0.0) -> None:
    """Pose messages at 2 Hz and a sighting every 0.1 s, the message first when both fall on one stamp;
    ``replay`` seconds after the path was driven, the peer drives it again."""
    for k in range(round(seconds / SIGHTING_PERIOD) + 1):
        t = start + k * SIGHTING_PERIOD
        if k % round(MESSAGE_PERIOD / SIGHTING_PERIOD) == 0:
            aligner.add_peer_pose(PEER, t, peer_path(t - replay))
        aligner.add_sighting(sighting_of(seen_peer(t - replay), t, PEER, rng, *sigmas), OWN)


def frame_error(found: Pose2, truth: Pose2 = TRUE) -> tuple[float, float]:
    return math.hypot(found.x - truth.x, found.y - truth.y), abs(wrap_angle(found.theta - truth.theta))


def estimate(aligner: FrameAligner, peer: int = PEER) -> Pose2:
    e = aligner.stats()["peers"][str(peer)]["estimate"]
    return Pose2(e["x"], e["y"], e["theta"])


# --- interpolation -----------------------------------------------------------


def test_peer_poses_interpolate_between_bracketing_messages_with_wrapped_heading():
    poses = PoseHistory(max_len=10, max_gap=1.0)
    poses.add(1.0, Pose2(0.0, 0.0, 3.0))
    poses.add(1.5, Pose2(1.0, -2.0, -3.0))  # 3.0 → -3.0 turns 0.28 rad through pi, not 6 rad back
    mid = poses.at(1.25)
    assert (mid.x, mid.y) == pytest.approx((0.5, -1.0))
    assert abs(wrap_angle(mid.theta - math.pi)) < 1e-9
    assert poses.at(1.0) == Pose2(0.0, 0.0, 3.0)
    assert poses.at(0.9) is None and poses.at(1.6) is None  # not bracketed
    poses.add(3.0, Pose2(5.0, 5.0, 0.0))
    assert poses.at(2.0) is None  # bracketed, but the messages are 1.5 s > max_gap apart


def test_peer_poses_keep_the_latest_messages_in_stamp_order():
    poses = PoseHistory(max_len=3, max_gap=5.0)
    for t in (1.0, 3.0, 2.0, 4.0):  # one late message slots in
        poses.add(t, Pose2(t, 0.0, 0.0))
    assert len(poses) == 3
    assert poses.latest == (4.0, Pose2(4.0, 0.0, 0.0))
    assert poses.at(1.5) is None  # the oldest was dropped
    assert poses.at(2.5).x == pytest.approx(2.5)


# --- sighting geometry -------------------------------------------------------


def test_two_exact_sightings_of_a_moving_peer_recover_all_three_degrees_of_freedom():
    exact = {"range_sigma": 0.001, "bearing_sigma": 0.001, "own_position_sigma": 0.0, "own_heading_sigma": 0.0, "peer_position_sigma": 0.001}
    aligner = FrameAligner(FrameAlignmentConfig(**exact, min_sightings=2, solve_every=1, min_travel=0.2))
    for t in (0.0, 2.0):
        aligner.add_peer_pose(PEER, t, peer_path(t))
        aligner.add_sighting(sighting_of(seen_peer(t), t, PEER), OWN)
    assert aligner.status(PEER) == "estimated"
    dxy, dtheta = frame_error(estimate(aligner))
    assert dxy < 1e-3 and dtheta < 1e-3


#: The noise model of the noisy tests' camera: 3 cm in range, 1° in bearing, poses exact.
MATCHED = {"range_sigma": 0.03, "bearing_sigma": math.radians(1.0), "own_position_sigma": 0.0, "own_heading_sigma": 0.0, "peer_position_sigma": 0.005}


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_ten_noisy_sightings_give_the_frame_within_its_sigmas(seed):
    rng = np.random.default_rng(seed)
    aligner = FrameAligner(FrameAlignmentConfig(**MATCHED, min_interval=0.4, min_sightings=5, solve_every=1, max_sigma_theta=math.radians(5.0)))
    drive(aligner, 4.0, rng=rng, sigmas=(0.03, math.radians(1.0)))  # 0.6 m of the peer's path
    stats = aligner.stats()["peers"][str(PEER)]
    assert aligner.status(PEER) == "estimated"
    assert stats["sightings_used"] >= 9 and stats["outliers"] == 0
    dxy, dtheta = frame_error(estimate(aligner))
    sigma = stats["sigmas"]
    assert dxy < 0.05 and dtheta < math.radians(3.0)
    assert dxy < 3.0 * math.hypot(sigma["x"], sigma["y"]) and dtheta < 3.0 * sigma["theta"]
    assert aligner.frame(PEER) is None  # estimated, not confirmed


def test_the_default_noise_model_needs_more_of_the_peers_path_before_it_trusts_the_rotation():
    aligner = FrameAligner()
    drive(aligner, 3.0)  # 0.45 m: enough travel, but a 2° heading sigma needs more
    stats = aligner.stats()["peers"][str(PEER)]
    assert aligner.status(PEER) == "unknown" and stats["why"] == "too uncertain"
    assert stats["sigmas"]["theta"] > aligner.config.max_sigma_theta
    drive(aligner, 5.0, start=3.1)
    assert aligner.status(PEER) == "estimated"


def test_a_single_sighting_and_a_standing_peer_leave_the_rotation_unknown():
    aligner = FrameAligner()
    aligner.add_peer_pose(PEER, 0.0, peer_path(0.0))
    aligner.add_sighting(sighting_of(seen_peer(0.0), 0.0, PEER), OWN)
    assert aligner.status(PEER) == "unknown"
    standing = FrameAligner()
    for k in range(40):  # the peer stands still for 4 s: any rotation about it fits
        t = 0.1 * k
        if k % 5 == 0:
            standing.add_peer_pose(PEER, t, peer_path(0.0))
        standing.add_sighting(sighting_of(seen_peer(0.0), t, PEER), OWN)
    assert standing.status(PEER) == "unknown"
    assert standing.stats()["peers"][str(PEER)]["why"].startswith("rotation unobservable")
    assert standing.check_map(PEER, Arena([regular_polygon((0, 0), 1.0)]).truth_map(0.05), None, 4.0) is None


def test_a_sighting_of_another_robot_under_the_peers_id_is_an_outlier_and_counted():
    rng = np.random.default_rng(3)
    aligner = FrameAligner()
    drive(aligner, 2.0, rng=rng, sigmas=(0.02, math.radians(0.5)))
    assert aligner.status(PEER) == "unknown"  # 0.3 m of path: the rotation is not yet known
    aligner.add_peer_pose(PEER, 2.5, peer_path(2.5))
    aligner.add_sighting(sighting_of([other_path(2.3).x, other_path(2.3).y], 2.3, PEER), OWN)  # wrong identity
    drive(aligner, 7.0, start=2.5, rng=rng, sigmas=(0.02, math.radians(0.5)))
    stats = aligner.stats()
    assert aligner.status(PEER) == "confirmed"
    assert stats["peers"][str(PEER)]["outliers"] == 1
    assert stats["outliers"] == 1
    dxy, dtheta = frame_error(estimate(aligner))
    assert dxy < 0.05 and dtheta < math.radians(2.0)


def test_mutually_inconsistent_sightings_confirm_nothing():
    """The camera keeps calling two different robots by the peer's id: no frame explains both."""
    aligner = FrameAligner()
    for k in range(60):
        t = 0.1 * k
        if k % 5 == 0:
            aligner.add_peer_pose(PEER, t, peer_path(t))
        seen = seen_peer(t) if k % 4 < 2 else np.array([other_path(t).x, other_path(t).y])
        aligner.add_sighting(sighting_of(seen, t, PEER), OWN)
    stats = aligner.stats()["peers"][str(PEER)]
    assert aligner.status(PEER) == "unknown"
    assert stats["why"] == "inconsistent sightings"
    assert stats["outliers"] > 0
    assert aligner.check_map(PEER, Arena([regular_polygon((0, 0), 1.0)]).truth_map(0.05), None, 6.0) is None
    assert aligner.frame(PEER) is None


def test_a_sighting_before_the_peers_next_pose_message_waits_for_it():
    aligner = FrameAligner()
    aligner.add_peer_pose(PEER, 0.0, peer_path(0.0))
    aligner.add_sighting(sighting_of(seen_peer(0.3), 0.3, PEER), OWN)
    assert aligner.stats()["peers"][str(PEER)]["pending"] == 1
    assert aligner.stats()["peers"][str(PEER)]["sightings"] == 0
    aligner.add_peer_pose(PEER, 0.5, peer_path(0.5))
    assert aligner.stats()["peers"][str(PEER)]["pending"] == 0
    assert aligner.stats()["peers"][str(PEER)]["sightings"] == 1


def test_bad_sightings_are_counted_and_dropped():
    aligner = FrameAligner()
    aligner.add_peer_pose(PEER, 0.0, peer_path(0.0))
    aligner.add_sighting(Sighting(0.0, None, 0.8, 0.1), OWN)
    aligner.add_sighting(Sighting(0.2, PEER, math.nan, 0.1), OWN)
    aligner.add_sighting(Sighting(0.4, PEER, 0.8, 0.1), Pose2(math.inf, 0.0, 0.0))
    aligner.add_sighting(Sighting(-5.0, PEER, 0.8, 0.1), OWN)  # older than every message: never bracketed
    aligner.add_peer_pose(PEER, 0.6, Pose2(math.nan, 0.0, 0.0))
    stats = aligner.stats()
    assert stats["sightings_received"] == 4
    assert (stats["dropped_unidentified"], stats["dropped_invalid"], stats["dropped_unbracketed"]) == (1, 3, 1)
    assert stats["peers"][str(PEER)]["sightings"] == 0


def test_memory_stays_bounded_however_long_the_peer_is_in_view():
    config = FrameAlignmentConfig(max_sightings=30, max_pending=5, history=20, min_sightings=10)
    aligner = FrameAligner(config)
    drive(aligner, 60.0)
    stats = aligner.stats()["peers"][str(PEER)]
    assert stats["sightings"] <= 30
    assert stats["pose_messages"] == 20
    for k in range(20):  # no pose messages any more: sightings wait, at most max_pending of them
        aligner.add_sighting(sighting_of(seen_peer(70 + k), 70.0 + k, OTHER), OWN)
    assert aligner.stats()["peers"][str(OTHER)]["pending"] == 5
    assert aligner.stats()["dropped_pending_overflow"] == 15


# --- confirmation by map matching and withdrawal -------------------------------


@pytest.fixture(scope="module")
def local_map() -> MapImage:
    """Our map: the thesis hexagon with two boxes (not symmetric), in our frame."""
    boxes = [rectangle((0.8, 0.5), (0.6, 0.4)), rectangle((-1.05, -0.4), (0.3, 1.2))]
    return Arena([regular_polygon((0.0, 0.0), 2.5, 6, 0.0)], boxes).truth_map(0.05)


def contradiction(m: MapImage) -> MapImage:
    """A map whose free cells are our walls and whose walls are our free cells."""
    px = m.pixels.copy()
    px[m.pixels == FREE], px[m.pixels == OCCUPIED] = OCCUPIED, FREE
    return MapImage(px, m.resolution, m.origin_x, m.origin_y)


def test_a_map_that_agrees_confirms_and_refines_the_frame(local_map):
    rng = np.random.default_rng(11)
    aligner = FrameAligner()
    drive(aligner, SEEN_FOR, rng=rng, sigmas=(0.03, math.radians(1.0)))
    assert aligner.status(PEER) == "confirmed"  # on the sightings alone, until a map can judge it
    assert aligner.stats()["peers"][str(PEER)]["refined"] is False
    peer_map = transform_map(local_map, TRUE.inverse())  # the same room, as the peer holds it
    frame = aligner.check_map(PEER, peer_map, local_map, SEEN_FOR)
    assert aligner.status(PEER) == "confirmed"
    assert frame == aligner.frame(PEER)
    dxy, dtheta = frame_error(frame)
    assert dxy < 0.02 and dtheta < math.radians(0.5)
    stats = json.loads(json.dumps(aligner.stats()))  # JSON-ready, as summary.json takes it
    assert stats["peers"][str(PEER)]["refined"] is True
    assert stats["peers"][str(PEER)]["confirmed_at"] < SEEN_FOR and stats["confirmations"] == 1
    assert stats["peers"][str(PEER)]["T"] == pytest.approx({"x": frame.x, "y": frame.y, "theta": frame.theta})
    latest = aligner.peer_pose(PEER)
    assert frame_error(latest, TRUE.compose(peer_path(SEEN_FOR)))[0] < 0.02


def test_the_first_map_that_disagrees_withdraws_a_frame_the_sightings_alone_confirmed(local_map):
    aligner = FrameAligner()
    drive(aligner, SEEN_FOR)
    assert aligner.status(PEER) == "confirmed"
    peer_map = transform_map(contradiction(local_map), TRUE.inverse())
    assert aligner.check_map(PEER, peer_map, local_map, SEEN_FOR) is None
    stats = aligner.stats()
    assert aligner.status(PEER) == "unknown"
    assert stats["peers"][str(PEER)]["map_disagreements"] == 1 and stats["withdrawals"] == 1


def test_without_overlap_to_judge_the_sightings_alone_confirm(local_map):
    aligner = FrameAligner()
    drive(aligner, SEEN_FOR)
    far_away = MapImage.blank(20.0, 20.0, 21.0, 21.0, 0.05, FREE)
    frame = aligner.check_map(PEER, far_away, local_map, SEEN_FOR)
    assert aligner.status(PEER) == "confirmed" and frame is not None
    assert aligner.stats()["peers"][str(PEER)]["refined"] is False
    assert frame_error(frame)[0] < 0.02


def test_an_estimate_too_loose_for_the_sightings_alone_waits_for_a_map_match(local_map):
    aligner = FrameAligner()
    drive(aligner, 4.5)  # heading sigma between the sightings-alone and the map-match limits
    sigma = aligner.stats()["peers"][str(PEER)]["sigmas"]["theta"]
    assert aligner.config.max_sigma_theta < sigma < aligner.config.max_sigma_theta_map
    assert aligner.status(PEER) == "estimated"
    assert aligner.check_map(PEER, transform_map(local_map, TRUE.inverse()), None, 4.5) is None  # nothing to judge by
    far_away = MapImage.blank(20.0, 20.0, 21.0, 21.0, 0.05, FREE)
    assert aligner.check_map(PEER, far_away, local_map, 4.6) is None  # no overlap: still nothing
    assert aligner.status(PEER) == "estimated"
    frame = aligner.check_map(PEER, transform_map(local_map, TRUE.inverse()), local_map, 4.7)
    assert aligner.status(PEER) == "confirmed" and aligner.stats()["peers"][str(PEER)]["refined"] is True
    dxy, dtheta = frame_error(frame)
    assert dxy < 0.02 and dtheta < math.radians(0.5)


def test_a_peer_driving_straight_is_confirmed_only_by_a_map(local_map):
    """Two robots driving straight at one speed are rigidly alike: a wrong robot's sightings would
    fit as well, so the sightings alone do not confirm."""
    aligner = FrameAligner()
    for k in range(101):
        t = 0.1 * k
        straight = Pose2(0.15 * t, 0.0, 0.0)
        if k % 5 == 0:
            aligner.add_peer_pose(PEER, t, straight)
        seen = TRUE.compose(straight)
        aligner.add_sighting(sighting_of([seen.x, seen.y], t, PEER), OWN)
    assert aligner.status(PEER) == "estimated"
    assert "straight" in aligner.stats()["peers"][str(PEER)]["why"]
    assert aligner.check_map(PEER, MapImage.blank(20.0, 20.0, 21.0, 21.0, 0.05, FREE), local_map, 10.0) is None
    assert aligner.status(PEER) == "estimated"


def test_a_confirmed_frame_whose_maps_collapse_is_withdrawn_and_estimated_again(local_map):
    aligner = FrameAligner()
    drive(aligner, SEEN_FOR)
    aligner.check_map(PEER, transform_map(local_map, TRUE.inverse()), local_map, SEEN_FOR)
    assert aligner.status(PEER) == "confirmed"
    bad = transform_map(contradiction(local_map), TRUE.inverse())
    for k in range(aligner.config.withdraw_after - 1):
        assert aligner.check_map(PEER, bad, local_map, 4.0 + k) is not None  # one collapse is not enough
    assert aligner.check_map(PEER, transform_map(local_map, TRUE.inverse()), local_map, 6.0) is not None  # agrees again: reset
    for k in range(aligner.config.withdraw_after):
        result = aligner.check_map(PEER, bad, local_map, 7.0 + k)
    assert result is None
    stats = aligner.stats()
    assert aligner.status(PEER) == "unknown" and aligner.frame(PEER) is None and aligner.peer_pose(PEER) is None
    assert stats["withdrawals"] == 1 and stats["peers"][str(PEER)]["withdrawals"] == 1
    assert stats["peers"][str(PEER)]["sightings"] == 0  # the sightings behind the wrong frame are gone
    drive(aligner, SEEN_FOR, start=20.0, replay=20.0)  # back where we see it well
    assert aligner.status(PEER) == "confirmed"
    assert frame_error(estimate(aligner))[0] < 0.02


def test_a_map_match_that_slides_farther_than_the_sightings_allow_is_refused(local_map):
    """The peer's map says its frame is 0.12 m off (its SLAM drifted, or a passage let the match
    slide): far outside the sightings' few centimetres, so the sightings' frame stands."""
    rng = np.random.default_rng(5)
    aligner = FrameAligner()
    drive(aligner, SEEN_FOR, rng=rng, sigmas=(0.01, math.radians(0.3)))
    assert aligner.status(PEER) == "confirmed"
    before = aligner.frame(PEER)
    slid = TRUE.compose(Pose2(0.12, 0.0, 0.0))
    frame = aligner.check_map(PEER, transform_map(local_map, slid.inverse()), local_map, SEEN_FOR)
    stats = aligner.stats()
    assert frame == before and frame_error(frame)[0] < 0.02
    assert stats["refinements_refused"] == 1 and stats["peers"][str(PEER)]["refined"] is False
