"""OAK-D robot detector: red pixels in the observation window, on synthetic frames and through depthai;
the red blob's range and bearing from replayed colour plus aligned depth frames."""

from __future__ import annotations

import math
from datetime import timedelta

import cv2
import depthai as dai
import numpy as np
import pytest
from pydantic import ValidationError

from hardware.oakd import (
    RED,
    DetectorConfig,
    HsvRange,
    ObservationWindow,
    OakdConfig,
    OakdDetector,
    OakdError,
    count_red_pixels,
    detect,
    detect_robot,
    sync_outputs,
)
from hardware.blob_position import SpatialConfig

WINDOW = ObservationWindow(left=0.0, top=0.25, right=1.0, bottom=0.75)  # rows 100..300 of 400


def frame(*patches: tuple[slice, slice, tuple[int, int, int]]) -> np.ndarray:
    img = np.full((400, 640, 3), (90, 90, 90), np.uint8)  # grey background
    for rows, cols, bgr in patches:
        img[rows, cols] = bgr
    return img


def hue_of(bgr: tuple[int, int, int]) -> int:
    return int(cv2.cvtColor(np.array([[bgr]], np.uint8), cv2.COLOR_BGR2HSV)[0, 0, 0])


def test_counts_red_inside_the_window_only():
    img = frame(
        (slice(150, 170), slice(100, 140), (0, 0, 255)),  # 800 pure red px inside
        (slice(10, 60), slice(0, 640), (0, 0, 255)),  # red above the window
        (slice(200, 220), slice(300, 340), (0, 255, 0)),  # green inside
    )
    assert count_red_pixels(img, WINDOW, RED) == 800


def test_both_hue_ranges_around_zero_count():
    magenta_red, orange_red = (60, 0, 255), (0, 30, 255)
    assert hue_of(magenta_red) > 170 and hue_of(orange_red) < 10
    img = frame((slice(120, 130), slice(0, 50), magenta_red), (slice(200, 210), slice(0, 30), orange_red))
    assert count_red_pixels(img, WINDOW, RED) == 500 + 300
    assert count_red_pixels(img, WINDOW, RED[:1]) == 300


def test_dark_or_washed_out_red_is_not_red():
    img = frame((slice(150, 160), slice(0, 100), (0, 0, 40)), (slice(200, 210), slice(0, 100), (200, 200, 255)))
    assert count_red_pixels(img, WINDOW, RED) == 0


def test_threshold_decides_detection():
    config = DetectorConfig(window=WINDOW, min_red_pixels=800)
    assert detect_robot(frame((slice(150, 170), slice(100, 140), (0, 0, 255))), config)
    assert not detect_robot(frame((slice(150, 170), slice(100, 139), (0, 0, 255))), config)


def test_configuration_is_validated_and_loadable():
    config = DetectorConfig.model_validate(
        {"window": {"left": 0.2, "top": 0.1, "right": 0.8, "bottom": 0.9}, "min_red_pixels": 50,
         "red_ranges": [{"lower": [0, 100, 100], "upper": [8, 255, 255]}]}
    )
    assert config.red_ranges == (HsvRange(lower=(0, 100, 100), upper=(8, 255, 255)),)
    with pytest.raises(ValidationError):
        ObservationWindow(left=0.6, right=0.4)


def test_bad_frames_raise_the_detector_error():
    for bad in (np.zeros((10, 10), np.uint8), np.zeros((10, 10, 3), np.float32), np.zeros((0, 10, 3), np.uint8)):
        with pytest.raises(OakdError):
            count_red_pixels(bad, WINDOW, RED)


class Replay(dai.node.ThreadedHostNode):
    """Forwards frames sent from the host into the pipeline, as a camera would produce them."""

    def __init__(self) -> None:
        super().__init__()
        self.input = self.createInput()
        self.out = self.createOutput()

    def run(self) -> None:
        while self.isRunning():
            try:
                self.out.send(self.input.get())
            except dai.MessageQueue.QueueException:
                return


def img_frame(img: np.ndarray, kind: dai.ImgFrame.Type) -> dai.ImgFrame:
    f = dai.ImgFrame()
    f.setCvFrame(img, kind)
    return f


def test_frames_through_a_depthai_pipeline_without_a_device():
    config = OakdConfig(detector=DetectorConfig(window=WINDOW, min_red_pixels=500))
    with dai.Pipeline(False) as pipeline:
        replay = pipeline.create(Replay)
        frames_in = replay.input.createInputQueue()
        detector = OakdDetector(config)
        detector.attach(pipeline, replay.out)
        pipeline.start()
        assert detector.poll() is None
        frames_in.send(img_frame(frame((slice(150, 170), slice(100, 140), (0, 0, 255))), dai.ImgFrame.Type.BGR888i))
        seen = detector.poll(timeout_s=5.0)
        assert (seen.red_pixels, seen.robot_seen) == (800, True)
        frames_in.send(img_frame(frame((slice(150, 160), slice(0, 10), (0, 0, 255))), dai.ImgFrame.Type.BGR888p))
        unseen = detector.poll(timeout_s=5.0)
        assert (unseen.red_pixels, unseen.robot_seen) == (100, False)
        assert detector.latest is unseen and detector.frames == 2
        pipeline.stop()


def test_live_pipeline_reports_a_missing_camera():
    if dai.Device.getAllAvailableDevices():
        pytest.skip("an OAK device is attached")
    with pytest.raises(OakdError, match="no OAK device"):
        OakdDetector().open()
    with pytest.raises(OakdError, match="not open"):
        OakdDetector().poll()


# --------------------------------------------------------------------------- where the red robot is

BLOB = (slice(180, 220), slice(400, 440))  # 1600 red px, columns 400..439: right of the centre
FX = 320.0 / math.tan(math.radians(69.0) / 2)  # the default intrinsics at 640 px wide
BARE = SpatialConfig(mount_x=0.0, target_offset=0.0)  # camera at the robot's centre, range to the LEDs


def depth_frame(mm: float, dtype=np.uint16, *patches: tuple[slice, slice, float]) -> np.ndarray:
    depth = np.full((400, 640), mm, dtype)
    for rows, cols, value in patches:
        depth[rows, cols] = value
    return depth


def spatial(config: SpatialConfig = BARE) -> DetectorConfig:
    return DetectorConfig(window=WINDOW, min_red_pixels=500, spatial=config)


def test_blob_at_known_columns_and_depth_gives_range_and_bearing():
    seen = detect(frame((*BLOB, (0, 0, 255))), depth_frame(1500), spatial(), stamp=7.0).sighting
    offset = (419.5 - 319.5) / FX  # the blob's mean column against the principal point, in focal lengths
    assert seen.stamp == 7.0 and seen.robot_id is None
    assert seen.bearing == pytest.approx(-math.atan(offset), abs=1e-3)  # right of the centre: clockwise
    assert seen.bearing < -0.15
    assert seen.range == pytest.approx(1.5 * math.hypot(1.0, offset), abs=0.01)
    assert seen.confidence == pytest.approx(1.0)
    left = detect(frame((BLOB[0], slice(200, 240), (0, 0, 255))), depth_frame(1500), spatial(), 0.0).sighting
    assert left.bearing == pytest.approx(math.atan((319.5 - 219.5) / FX), abs=1e-3)


def test_mounting_pose_and_hull_offset_carry_the_fix_into_the_robot_frame():
    centred = (slice(180, 220), slice(300, 340))  # mean column 319.5: on the optical axis
    config = SpatialConfig(mount_x=0.1, mount_y=0.0, mount_yaw=math.pi / 2, target_offset=0.1)
    seen = detect(frame((*centred, (0, 0, 255))), depth_frame(2000), spatial(config), 0.0).sighting
    x, y = seen.position()
    assert (x, y) == pytest.approx((0.1, 2.1), abs=1e-6)  # camera looking left: 2 m to its LEDs + 0.1 m to the centre


def test_the_largest_blob_decides_and_other_red_is_ignored():
    img = frame((*BLOB, (0, 0, 255)), (slice(150, 160), slice(50, 70), (0, 0, 255)))  # 1600 px and 200 px
    depth = depth_frame(1000, np.uint16, (slice(150, 160), slice(50, 70), 3000))
    seen = detect(img, depth, spatial(), 0.0)
    assert seen.red_pixels == 1800 and seen.sighting.range == pytest.approx(math.hypot(1, 100 / FX), abs=0.01)


def test_median_depth_shrugs_off_outliers_and_partial_depth_lowers_confidence():
    img = frame((*BLOB, (0, 0, 255)))
    full = detect(img, depth_frame(1500), spatial(), 0.0).sighting
    holes = depth_frame(1500, np.uint16, (slice(180, 200), slice(400, 440), 0),
                        (slice(200, 203), slice(400, 440), 7000))
    partial = detect(img, holes, spatial(), 0.0).sighting
    assert partial.range == pytest.approx(full.range, abs=0.01)  # half the blob without depth, 120 px at 7 m
    assert partial.confidence == pytest.approx(0.5, abs=0.01) and partial.confidence < full.confidence
    small = detect(frame((slice(180, 200), slice(400, 430), (0, 0, 255))), depth_frame(1500), spatial(), 0.0).sighting
    assert small.confidence == pytest.approx(600 / 1500)  # a small blob is a weaker fix


@pytest.mark.parametrize("depth", [depth_frame(0), depth_frame(np.nan, np.float32), depth_frame(50), None])
def test_no_valid_depth_means_a_detection_without_sighting(depth):
    seen = detect(frame((*BLOB, (0, 0, 255))), depth, spatial(), 0.0)  # zeros, NaN, nearer than stereo sees, none
    assert seen.robot_seen and seen.sighting is None


def test_no_robot_means_no_sighting_even_with_depth():
    seen = detect(frame((slice(150, 160), slice(0, 10), (0, 0, 255))), depth_frame(1500), spatial(), 0.0)
    assert not seen.robot_seen and seen.sighting is None


def test_default_intrinsics_follow_the_configured_width_unless_set():
    assert SpatialConfig().intrinsics(640) == pytest.approx((FX, 319.5))
    assert SpatialConfig().intrinsics(1280)[0] == pytest.approx(2 * FX)
    assert SpatialConfig(fx=500.0, cx=330.0).intrinsics(640) == (500.0, 330.0)
    with pytest.raises(ValidationError):
        SpatialConfig(depth_min_m=5.0, depth_max_m=1.0)


def test_colour_and_depth_through_a_synced_depthai_pipeline_count_bad_depth(tmp_path):
    config = OakdConfig(detector=spatial())
    with dai.Pipeline(False) as pipeline:
        colour, depth = pipeline.create(Replay), pipeline.create(Replay)
        colour_in, depth_in = colour.input.createInputQueue(), depth.input.createInputQueue()
        detector = OakdDetector(config)
        detector.attach(pipeline, sync_outputs(pipeline, colour.out, depth.out, 0.05, on_host=True))
        pipeline.start()
        t0 = dai.Clock.now()

        def send(k: int, img: np.ndarray, mm: np.ndarray):
            for queue, message in ((colour_in, img_frame(img, dai.ImgFrame.Type.BGR888i)),
                                   (depth_in, img_frame(mm, dai.ImgFrame.Type.RAW16))):
                message.setTimestamp(t0 + timedelta(seconds=k))
                message.setSequenceNum(k)
                queue.send(message)
            return detector.poll(timeout_s=5.0)

        red = frame((*BLOB, (0, 0, 255)))
        seen = send(0, red, depth_frame(1500))
        assert seen.stamp == pytest.approx(t0.total_seconds()) and seen.sighting.stamp == seen.stamp  # capture time
        assert seen.sighting.range == pytest.approx(1.5 * math.hypot(1.0, 100 / FX), abs=0.01)
        assert seen.sighting.bearing == pytest.approx(-math.atan(100 / FX), abs=1e-3)
        blind = send(1, red, depth_frame(0))
        assert blind.robot_seen and blind.sighting is None
        misaligned = send(2, red, np.full((200, 320), 1500, np.uint16))
        assert misaligned.robot_seen and misaligned.sighting is None
        pipeline.stop()
    assert detector.stats() == {"frames": 3, "bad_frames": 0, "bad_depth": 1, "no_depth": 1, "sightings": 1}
