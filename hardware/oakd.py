"""OAK-D robot detector: red pixels in an observation window of the colour camera (the thesis' method),
and where the red robot is from the stereo depth.

The other robots show all-red LEDs; a robot is "seen" when the window of the frame
holds at least ``min_red_pixels`` pixels inside one of the red HSV ranges (OpenCV
hue is 0..180, red wraps around 0, hence two ranges). With a depth frame aligned to
the colour frame the detection also carries a sighting: the red blob's range and
bearing (``hardware.blob_position``). ``count_red_pixels``, ``detect_robot`` and
``detect`` are pure functions on frames; ``OakdDetector`` feeds them from a depthai v3
pipeline: ``dai.node.Camera`` → ``requestOutput`` (colour) and ``dai.node.StereoDepth``
aligned to the colour socket (depth), paired by a ``dai.node.Sync`` (``sync_outputs``).
Depth is used on the host, so a replay of colour plus depth frames tests the same code.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import timedelta

import cv2
import depthai as dai
import numpy as np
from pydantic import BaseModel, Field, model_validator

from hardware.blob_position import SpatialConfig, largest_blob, locate
from hardware.detection import Detection


class OakdError(Exception):
    """No camera, a pipeline that cannot run, or a frame that is not a BGR image."""


class HsvRange(BaseModel):
    lower: tuple[int, int, int]
    upper: tuple[int, int, int]


class ObservationWindow(BaseModel):
    """The part of the frame that is looked at, as fractions of its width and height."""

    left: float = Field(0.0, ge=0, le=1)
    top: float = Field(0.3, ge=0, le=1)
    right: float = Field(1.0, ge=0, le=1)
    bottom: float = Field(0.7, ge=0, le=1)

    @model_validator(mode="after")
    def _ordered(self) -> ObservationWindow:
        if not (self.left < self.right and self.top < self.bottom):
            raise ValueError("observation window needs left < right and top < bottom")
        return self

    def pixels(self, width: int, height: int) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1), never empty."""
        x0, x1 = round(self.left * width), max(round(self.right * width), round(self.left * width) + 1)
        y0, y1 = round(self.top * height), max(round(self.bottom * height), round(self.top * height) + 1)
        return x0, y0, min(x1, width), min(y1, height)


RED = (
    HsvRange(lower=(0, 120, 70), upper=(10, 255, 255)),
    HsvRange(lower=(170, 120, 70), upper=(180, 255, 255)),
)


class DetectorConfig(BaseModel):
    window: ObservationWindow = ObservationWindow()
    red_ranges: tuple[HsvRange, ...] = RED
    min_red_pixels: int = Field(300, ge=1, description="red pixels in the window that mean a robot")
    spatial: SpatialConfig = SpatialConfig()


def red_mask(frame_bgr: np.ndarray, window: ObservationWindow, hsv_ranges: Sequence[HsvRange]) -> np.ndarray:
    """The frame's pixels inside the window and any of the HSV ranges (full-frame bool mask)."""
    frame = np.asarray(frame_bgr)
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3 or frame.size == 0:
        raise OakdError(f"expected an H×W×3 uint8 BGR frame, got {frame.dtype} {frame.shape}")
    x0, y0, x1, y1 = window.pixels(frame.shape[1], frame.shape[0])
    hsv = cv2.cvtColor(np.ascontiguousarray(frame[y0:y1, x0:x1]), cv2.COLOR_BGR2HSV)
    mask = np.zeros(frame.shape[:2], dtype=bool)
    for r in hsv_ranges:
        mask[y0:y1, x0:x1] |= cv2.inRange(hsv, np.array(r.lower, np.uint8), np.array(r.upper, np.uint8)) > 0
    return mask


def count_red_pixels(frame_bgr: np.ndarray, window: ObservationWindow, hsv_ranges: Sequence[HsvRange]) -> int:
    """Pixels of the window inside any of the HSV ranges."""
    return int(np.count_nonzero(red_mask(frame_bgr, window, hsv_ranges)))


def detect_robot(frame_bgr: np.ndarray, config: DetectorConfig) -> bool:
    return count_red_pixels(frame_bgr, config.window, config.red_ranges) >= config.min_red_pixels


def depth_fits(depth_mm: np.ndarray, frame_shape: tuple[int, ...]) -> bool:
    """Whether a depth frame is a numeric H×W image of the colour frame's size (aligned to it)."""
    depth = np.asarray(depth_mm)
    return depth.ndim == 2 and np.issubdtype(depth.dtype, np.number) and depth.shape == tuple(frame_shape[:2])


def detect(frame_bgr: np.ndarray, depth_mm: np.ndarray | None, config: DetectorConfig, stamp: float) -> Detection:
    """The detection on one colour frame and its aligned depth frame (None: no depth, no sighting).

    ``OakdError`` for a colour frame that is not BGR; ``depth_mm`` must be ``depth_fits``.
    """
    return detect_on_mask(red_mask(frame_bgr, config.window, config.red_ranges), depth_mm, config, stamp)


def detect_on_mask(mask: np.ndarray, depth_mm: np.ndarray | None, config: DetectorConfig, stamp: float) -> Detection:
    """``detect`` from the frame's ``red_mask``."""
    red = int(np.count_nonzero(mask))
    seen = red >= config.min_red_pixels
    sighting = None
    if seen and depth_mm is not None:
        sighting = locate(largest_blob(mask), np.asarray(depth_mm), config.spatial, stamp)
    return Detection(stamp, red, seen, sighting)


class CameraConfig(BaseModel):
    width: int = 640
    height: int = 400
    fps: float = 10.0
    socket: str = Field("CAM_A", description="dai.CameraBoardSocket name of the colour camera")
    depth: bool = Field(True, description="stereo depth aligned to the colour camera, for the sighting's range")
    sync_threshold_s: float = Field(0.05, gt=0, description="colour and depth frames this close in time are a pair")


class OakdConfig(BaseModel):
    camera: CameraConfig = CameraConfig()
    detector: DetectorConfig = DetectorConfig()


def sync_outputs(pipeline: dai.Pipeline, colour: dai.Node.Output, depth: dai.Node.Output, threshold_s: float,
                 on_host: bool = False) -> dai.Node.Output:
    """A ``Sync`` node's output pairing ``colour`` and ``depth`` frames (a ``MessageGroup`` with both names)."""
    sync = pipeline.create(dai.node.Sync)
    sync.setRunOnHost(on_host)
    sync.setSyncThreshold(timedelta(seconds=threshold_s))
    colour.link(sync.inputs["colour"])
    depth.link(sync.inputs["depth"])
    return sync.out


class OakdDetector:
    """Latest-frame robot detection on an OAK-D (or on any depthai frame output).

    ``open()`` builds the live pipeline on the first OAK device; ``attach(pipeline,
    output)`` uses an output of an existing pipeline instead (a replay, a host node):
    colour ``ImgFrame``s, or ``MessageGroup``s of ``colour`` and aligned ``depth``
    (``sync_outputs``). ``poll()`` processes the newest queued frame, skipping older
    ones. Frames that cannot be used are counted: ``bad_frames`` (no BGR colour
    frame: no detection), ``bad_depth`` (a depth frame of another size or kind: a
    detection without sighting) and ``no_depth`` (a robot seen whose blob has too
    few valid depths: a detection without sighting).
    """

    def __init__(self, config: OakdConfig | None = None) -> None:
        self.config = config or OakdConfig()
        self._pipeline: dai.Pipeline | None = None
        self._queue: dai.MessageQueue | None = None
        self._owns_pipeline = False
        self.frames = 0
        self.bad_frames = 0
        self.bad_depth = 0
        self.no_depth = 0
        self.sightings = 0
        self.latest: Detection | None = None

    def __enter__(self) -> OakdDetector:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        cam_cfg = self.config.camera
        try:
            socket = dai.CameraBoardSocket.__members__[cam_cfg.socket]
        except KeyError as exc:
            raise OakdError(f"unknown camera socket {cam_cfg.socket!r}") from exc
        if not dai.Device.getAllAvailableDevices():
            raise OakdError("no OAK device found (is the camera plugged in, and is USB passed through?)")
        try:
            pipeline = dai.Pipeline()
            camera = pipeline.create(dai.node.Camera).build(socket)
            output = camera.requestOutput((cam_cfg.width, cam_cfg.height), dai.ImgFrame.Type.BGR888i, fps=cam_cfg.fps)
            if cam_cfg.depth:
                stereo = pipeline.create(dai.node.StereoDepth).build(True, fps=cam_cfg.fps)
                stereo.setDepthAlign(socket)  # depth pixels on the colour camera's pixels
                stereo.setOutputSize(cam_cfg.width, cam_cfg.height)
                output = sync_outputs(pipeline, output, stereo.depth, cam_cfg.sync_threshold_s)
            self.attach(pipeline, output)
            pipeline.start()
        except RuntimeError as exc:
            self.close()
            raise OakdError(f"cannot start the OAK pipeline: {exc}") from exc
        self._owns_pipeline = True

    def attach(self, pipeline: dai.Pipeline, output: dai.Node.Output) -> None:
        """Detect on ``output`` of ``pipeline`` (before the pipeline starts)."""
        self._pipeline = pipeline
        self._queue = output.createOutputQueue(maxSize=1, blocking=False)

    def poll(self, timeout_s: float = 0.0) -> Detection | None:
        """Detection on the newest frame, or None when no new frame came within ``timeout_s``."""
        if self._queue is None:
            raise OakdError("detector is not open")
        try:
            frames = self._queue.tryGetAll()
            if not frames and timeout_s > 0:
                frame = self._queue.get(timeout=timedelta(seconds=timeout_s))
                frames = [] if frame is None else [frame]
        except (RuntimeError, dai.MessageQueue.QueueException) as exc:
            raise OakdError(f"camera stream failed: {exc}") from exc
        if not frames:
            return None
        colour, depth = _colour_and_depth(frames[-1])
        try:
            image = None if colour is None else colour.getCvFrame()
            mask = red_mask(image, self.config.detector.window, self.config.detector.red_ranges)
        except OakdError:
            self.bad_frames += 1
            return None
        if depth is not None and not depth_fits(depth, mask.shape):
            self.bad_depth += 1
            depth = None
        # the capture time: depthai's host clock is the steady clock, time.monotonic() (the runtime's)
        detection = detect_on_mask(mask, depth, self.config.detector, colour.getTimestamp().total_seconds())
        self.frames += 1
        self.sightings += detection.sighting is not None
        self.no_depth += detection.robot_seen and depth is not None and detection.sighting is None
        self.latest = detection
        return detection

    def stats(self) -> dict[str, int]:
        return {"frames": self.frames, "bad_frames": self.bad_frames, "bad_depth": self.bad_depth,
                "no_depth": self.no_depth, "sightings": self.sightings}

    def close(self) -> None:
        pipeline, self._pipeline, self._queue = self._pipeline, None, None
        if pipeline is not None and self._owns_pipeline and pipeline.isRunning():
            pipeline.stop()
        self._owns_pipeline = False


def _colour_and_depth(message: dai.ImgFrame | dai.MessageGroup) -> tuple[dai.ImgFrame | None, np.ndarray | None]:
    """The colour frame and the depth image (None: none came) of one queued message."""
    if not isinstance(message, dai.MessageGroup):
        return message, None
    names = set(message.getMessageNames())
    colour = message["colour"] if "colour" in names else None
    return colour, message["depth"].getFrame() if "depth" in names else None
