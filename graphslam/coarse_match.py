"""Coarse alignment of a scan to a submap, for loop closures beyond ICP's basin of convergence.

After a long loop the pose estimate can be metres and tens of degrees off. ICP
started there settles in a wrong local minimum, so the start is found globally
within a window, in two cheap steps that exploit the structure of buildings:

1. heading: walls give sharp peaks in the histogram of local segment directions
   (mod π); the circular cross-correlation of the scan's and the submap's
   histograms gives the heading correction;
2. translation: with the heading fixed, the scan's points are correlated with a
   blurred raster of the submap over the translation window (OpenCV
   ``matchTemplate``).

The result is only a starting pose: ICP refines it and the fitness gate decides.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from common.types import Pose2

_BINS = 180  # 1° direction bins


def segment_directions(points: np.ndarray, min_len: float = 0.02, max_len: float = 0.3) -> np.ndarray:
    """Directions (mod π) of segments between every other point of a scan in beam order."""
    if len(points) < 3:
        return np.zeros(0)
    d = points[2:] - points[:-2]
    n = np.hypot(d[:, 0], d[:, 1])
    ok = (n > min_len) & (n < max_len)
    return np.mod(np.arctan2(d[ok, 1], d[ok, 0]), math.pi)


def _histogram(directions: np.ndarray) -> np.ndarray:
    h, _ = np.histogram(directions, bins=_BINS, range=(0.0, math.pi))
    kernel = np.exp(-0.5 * (np.arange(-5, 6) / 2.0) ** 2)
    h = np.convolve(np.r_[h[-5:], h, h[:5]].astype(float), kernel, "valid")
    return h / (np.linalg.norm(h) + 1e-12)


def heading_corrections(query: np.ndarray, reference: np.ndarray, max_correction: float, count: int = 2) -> list[float]:
    """The ``count`` best rotations [rad] (|r| ≤ ``max_correction``) taking ``query`` directions onto ``reference``'s."""
    if len(query) < 10 or len(reference) < 10:
        return []
    hq, hr = _histogram(query), _histogram(reference)
    limit = int(round(math.degrees(max_correction)))
    shifts = np.arange(-limit, limit + 1)
    score = np.array([np.dot(np.roll(hq, s), hr) for s in shifts])
    picked: list[int] = []
    for s in shifts[np.argsort(-score)]:
        if all(abs(s - p) > 3 for p in picked):  # distinct peaks, not the shoulders of one
            picked.append(int(s))
        if len(picked) == count:
            break
    return [math.radians(s) for s in picked]


def translation_correction(query: np.ndarray, reference: np.ndarray, window: float, resolution: float = 0.1) -> tuple[float, float] | None:
    """Shift (dx, dy) within ±``window`` that best lays ``query`` points on ``reference`` points (world frame)."""
    if len(query) < 10 or len(reference) < 10:
        return None
    lo = np.minimum(query.min(axis=0) - window, reference.min(axis=0)) - resolution
    hi = np.maximum(query.max(axis=0) + window, reference.max(axis=0)) + resolution
    size = np.ceil((hi - lo) / resolution).astype(int) + 1
    image = np.zeros((size[1], size[0]), np.float32)
    cells = np.floor((reference - lo) / resolution).astype(int)
    image[cells[:, 1], cells[:, 0]] = 1.0
    image = cv2.GaussianBlur(image, (0, 0), 1.0)
    q_lo = query.min(axis=0)
    q_cells = np.floor((query - q_lo) / resolution).astype(int)
    template = np.zeros((q_cells[:, 1].max() + 1, q_cells[:, 0].max() + 1), np.float32)
    template[q_cells[:, 1], q_cells[:, 0]] = 1.0
    scores = cv2.matchTemplate(image, template, cv2.TM_CCORR)
    # the template's corner sits at `home` when the shift is zero
    home = np.floor((q_lo - lo) / resolution).astype(int)
    w = int(math.ceil(window / resolution))
    r0, c0 = max(0, home[1] - w), max(0, home[0] - w)
    sub = scores[r0 : home[1] + w + 1, c0 : home[0] + w + 1]
    if sub.size == 0:
        return None
    r, c = np.unravel_index(int(np.argmax(sub)), sub.shape)
    return ((c + c0 - home[0]) * resolution, (r + r0 - home[1]) * resolution)


def coarse_starts(points: np.ndarray, guess: Pose2, reference_points: np.ndarray, reference_directions: np.ndarray, max_heading: float, window: float) -> list[Pose2]:
    """Candidate start poses for ICP: best headings, each with its best translation."""
    starts = []
    for dtheta in heading_corrections(np.mod(segment_directions(points) + guess.theta, math.pi), reference_directions, max_heading):
        turned = Pose2(guess.x, guess.y, guess.theta + dtheta)
        shift = translation_correction(turned.transform_points(points), reference_points, window)
        if shift is not None:
            starts.append(Pose2(guess.x + shift[0], guess.y + shift[1], turned.theta))
    return starts
