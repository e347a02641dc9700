"""Where the red blob is: range and bearing in the robot frame, from a depth frame aligned to the colour frame.

The blob is the largest connected component of red pixels in the observation
window. Its depth is the median of the valid depths over the blob (the OAK-D's
``StereoDepth`` output aligned to the colour camera: uint16 millimetres along
the optical axis, 0 = no depth). The blob's mean column ``u`` and that depth
``Z`` back-project through the colour camera's pinhole (``fx``, ``cx``) to the
point ``(Z, -(u - cx) Z / fx)`` in the camera's REP-103 frame (x forward, y
left: columns right of the centre are negative bearings), which the camera's
mounting pose carries into the robot frame. The LEDs are on the seen robot's
hull, so its centre lies ``target_offset`` farther along the ray.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from pydantic import BaseModel, Field, model_validator

from common.types import Pose2, Sighting


class SpatialConfig(BaseModel):
    """The colour camera's intrinsics and mounting, and what makes a depth fix trustworthy."""

    hfov_deg: float = Field(69.0, gt=0, lt=180, description="horizontal field of view of the colour camera (OAK-D: 69)")
    fx: float | None = Field(None, gt=0, description="focal length in pixels; None: from hfov_deg and the frame width")
    cx: float | None = Field(None, description="principal point column; None: the frame's centre")
    mount_x: float = Field(0.05, description="camera position ahead of the robot's centre (m)")
    mount_y: float = Field(0.0, description="camera position left of the robot's centre (m)")
    mount_yaw: float = Field(0.0, description="camera heading in the robot frame, counter-clockwise (rad)")
    target_offset: float = Field(0.1, ge=0, description="seen robot's centre behind its LEDs, along the ray (m)")
    depth_min_m: float = Field(0.2, ge=0, description="nearer depths are invalid (stereo's minimum)")
    depth_max_m: float = Field(8.0, gt=0, description="farther depths are invalid")
    min_depth_pixels: int = Field(20, ge=1, description="blob pixels with valid depth needed for a sighting")
    full_confidence_pixels: int = Field(
        1500, ge=1, description="blob size (px) from which size no longer lowers confidence"
    )

    @model_validator(mode="after")
    def _ordered(self) -> SpatialConfig:
        if self.depth_min_m >= self.depth_max_m:
            raise ValueError("depth_min_m must be below depth_max_m")
        return self

    def intrinsics(self, width: int) -> tuple[float, float]:
        """``(fx, cx)`` for frames ``width`` pixels wide."""
        fx = self.fx if self.fx is not None else (width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)
        return fx, self.cx if self.cx is not None else (width - 1) / 2.0


def largest_blob(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of a non-zero ``mask`` (bool, same shape; all False when empty)."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats((mask > 0).astype(np.uint8), connectivity=8)
    if count <= 1:
        return np.zeros(mask.shape, bool)
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def valid_depth(depth: np.ndarray, config: SpatialConfig) -> np.ndarray:
    """Pixels whose depth (mm) is finite and within the configured range."""
    d = depth.astype(np.float64, copy=False)
    with np.errstate(invalid="ignore"):
        return np.isfinite(d) & (d >= config.depth_min_m * 1000.0) & (d <= config.depth_max_m * 1000.0)


def locate(blob: np.ndarray, depth_mm: np.ndarray, config: SpatialConfig, stamp: float) -> Sighting | None:
    """The blob's sighting (``robot_id`` None), or None when fewer than ``min_depth_pixels`` of it have depth.

    ``blob`` is a full-frame bool mask, ``depth_mm`` the aligned depth frame of the same shape.
    Confidence is the share of the blob with valid depth times its size relative to ``full_confidence_pixels``.
    """
    rows, cols = np.nonzero(blob)
    ok = valid_depth(depth_mm[rows, cols], config)
    if np.count_nonzero(ok) < config.min_depth_pixels:
        return None
    z = float(np.median(depth_mm[rows[ok], cols[ok]])) / 1000.0
    fx, cx = config.intrinsics(blob.shape[1])
    along = np.array([z, -(float(cols.mean()) - cx) * z / fx])  # camera frame, REP-103
    along *= (np.linalg.norm(along) + config.target_offset) / np.linalg.norm(along)
    x, y = Pose2(config.mount_x, config.mount_y, config.mount_yaw).transform_points(along[None])[0]
    confidence = (np.count_nonzero(ok) / len(rows)) * min(1.0, len(rows) / config.full_confidence_pixels)
    return Sighting(stamp, None, math.hypot(x, y), math.atan2(y, x), float(confidence))
