"""Correlative scan matching: an exhaustive search over a pose window, with an ambiguity measure.

ICP needs a start inside its basin of convergence; after a long loop the estimate
can be metres and tens of degrees off. Here every pose of a grid over the window
(``heading_step`` in rotation, ``resolution`` in translation) is scored by the mean
likelihood of the scan's points in a likelihood field of the reference points
(a Gaussian of the distance to the nearest reference point), as in Olson's
real-time correlative scan matching. Per heading the translations are scored
at once: by OpenCV's ``matchTemplate`` of the rasterised scan against the field,
or, when that raster is large against the scan's points and the window (a fine
search), by looking the field up at every shift of every point.

Besides the best pose, the search reports the best score found *away* from it
(farther than ``exclusion``): a corridor, or a room with a twin, scores almost as
well somewhere else, and a match there must not be trusted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from common.types import Pose2


@dataclass(frozen=True, slots=True)
class CorrelativeMatch:
    pose: Pose2  # best pose of the scan frame in the reference frame
    score: float  # mean likelihood of the scan's points there, 0..1
    runner_up: float  # best score farther than the exclusion from ``pose``

    @property
    def ambiguity(self) -> float:
        """``runner_up / score``: near 1 when another place fits as well (a corridor), low for a unique fit."""
        return self.runner_up / self.score if self.score > 0 else 1.0


def correlative_search(
    points: np.ndarray,
    reference: np.ndarray,
    prior: Pose2,
    translation_window: float,
    heading_window: float,
    resolution: float = 0.1,
    heading_step: float = math.radians(1.0),
    sigma: float = 0.1,
    exclusion: tuple[float, float] = (1.0, math.radians(10.0)),
) -> CorrelativeMatch | None:
    """The best pose of ``points`` (N×2, scan frame) on ``reference`` (M×2, reference frame) within
    ±``translation_window`` [m] and ±``heading_window`` [rad] of ``prior``; None without enough points."""
    if len(points) < 10 or len(reference) < 10:
        return None
    w = int(math.ceil(translation_window / resolution))
    headings = prior.theta + np.arange(-heading_window, heading_window + 1e-12, heading_step)
    reach = float(np.max(np.hypot(points[:, 0], points[:, 1])))
    lo = np.array([prior.x, prior.y]) - reach - (w + 2) * resolution
    size = int(math.ceil(2 * (reach + (w + 2) * resolution) / resolution)) + 1
    field = _likelihood_field(reference, lo, size, resolution, sigma)
    scores = np.empty((len(headings), 2 * w + 1, 2 * w + 1), np.float32)
    for h, theta in enumerate(headings):
        c, s = math.cos(theta), math.sin(theta)
        world = points @ np.array([[c, s], [-s, c]]) + (prior.x, prior.y)
        cells = np.floor((world - lo) / resolution).astype(int)
        scores[h] = _correlate(field, cells, w) / len(points)
    best = np.unravel_index(int(np.argmax(scores)), scores.shape)
    h, r, c = (int(i) for i in best)
    dx, dy = (c - w) * resolution, (r - w) * resolution
    ex_t, ex_r = exclusion
    rows, cols = np.mgrid[-w : w + 1, -w : w + 1] * resolution
    near_t = np.hypot(cols - dx, rows - dy) <= ex_t
    near_r = np.abs(headings - headings[h]) <= ex_r
    away = np.where(near_r[:, None, None] & near_t[None], -np.inf, scores)
    return CorrelativeMatch(
        Pose2(prior.x + dx, prior.y + dy, float(headings[h])), float(scores[best]), float(max(away.max(), 0.0))
    )


_MAX_LOOKUPS = 4_000_000  # 16 MB of float32 patches: a ±0.5 m window at 5 cm holds 441 offsets, so 9000 points


def _correlate(field: np.ndarray, cells: np.ndarray, w: int) -> np.ndarray:
    """The sums of ``field`` over ``cells`` (N×2: column, row) shifted by every (row, column) offset in
    [-w, w]², as a (2w+1)×(2w+1) array; every shifted cell lies inside ``field``.

    Two ways to the same sums, whichever is cheaper: few points and offsets against the scan's raster (a
    fine resolution, a narrow window) look the field up at every offset of every point; otherwise OpenCV's
    ``matchTemplate`` correlates the rasterised scan with the field, at a cost that grows with the raster.
    """
    corner = cells.min(axis=0)
    span = cells.max(axis=0) - corner + 1
    side = 2 * w + 1
    lookups = len(cells) * side**2
    # per cell of its window matchTemplate costs about 20 lookups, and a pass of lookups a fixed 70 000 or so
    # (timed on the searches of the MIT log: docs/speed.md); either way gives the same sums. The lookups hold
    # one float per lookup at once, so a wide window over a dense scan correlates instead.
    if lookups <= _MAX_LOOKUPS and lookups + 70_000 <= 20 * (span[0] + 2 * w) * (span[1] + 2 * w):
        patches = sliding_window_view(field, (side, side))  # patches[r, c]: the field from row r, column c on
        return patches[cells[:, 1] - w, cells[:, 0] - w].sum(axis=0, dtype=np.float64)
    template = np.zeros((span[1], span[0]), np.float32)
    np.add.at(template, (cells[:, 1] - corner[1], cells[:, 0] - corner[0]), 1.0)
    r0, c0 = corner[1] - w, corner[0] - w  # where the template's corner sits at the window's lowest shift
    window = field[r0 : r0 + span[1] + 2 * w, c0 : c0 + span[0] + 2 * w]
    return cv2.matchTemplate(window, template, cv2.TM_CCORR)


def _likelihood_field(reference: np.ndarray, lo: np.ndarray, size: int, resolution: float, sigma: float) -> np.ndarray:
    """``exp(-d² / 2σ²)`` of the distance ``d`` to the nearest reference point, on a size×size raster from ``lo``."""
    occupied = np.full((size, size), 255, np.uint8)
    cells = np.floor((reference - lo) / resolution).astype(int)
    inside = np.all((cells >= 0) & (cells < size), axis=1)
    occupied[cells[inside, 1], cells[inside, 0]] = 0
    distance = cv2.distanceTransform(occupied, cv2.DIST_L2, 5) * resolution
    return np.exp(-0.5 * (distance / sigma) ** 2).astype(np.float32)
