"""Correlative map-to-map matching: the rotation and translation that lay one map image on another.

Cells vote by the ``occupancy.metrics`` thresholds (free, occupied; unknown and
grey cells abstain). Walls are the evidence: free on free proves little, since
two partial maps of one room agree there at many poses and rewarding it slides
them to wherever they overlap most. A pose's score is, per wall cell of the
moving map, 1 on a reference wall, 0.5 beside one and -1 on reference free
space away from walls, and per free cell of the moving map -1 on a reference
wall, over the moving map's wall count. Per heading, OpenCV's ``matchTemplate``
scores every translation of the turned map at once (one correlation per term).

Translations are searched around where the moving map's centre lands, so that
a heading step moves no content far from its place. Without a prior the whole
circle and every overlapping shift is searched on a coarse grid; its distinct
peaks are followed down a pyramid of grids twice as fine each to the full grid
(``theta_step`` and one cell), the best to a sub-cell / sub-step optimum by
parabolic interpolation. A runner-up at a distinct pose that scores nearly as
well means the match is ambiguous (a symmetric room; a map whose only wall is
straight slides along it) and the match is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.types import Pose2, wrap_angle
from occupancy.map_image import FREE, OCCUPIED, UNKNOWN, MapImage
from occupancy.metrics import free_cells, occupied_cells
from occupancy.transform import pixel_affine

#: Label image values: what a cell votes.
_ABSTAIN, _FREE, _OCCUPIED = 0, 1, 2
_FREE_LUT = np.array([0.0, 1.0, 0.0], np.float32)
_KNOWN = np.array([0.0, 1.0, 1.0], np.float32)
_WALL = np.array([0.0, 0.0, 1.0], np.float32)
_NEIGHBOURS = np.ones((3, 3), np.uint8)
#: Times a refinement window may be re-centred on its edge's best.
_CLIMBS = 6
#: Cells a coarse heading step moves the moving map's rim: the next finer level's window covers it.
_RIM_CELLS = 2.0


class MapMatchConfig(BaseModel):
    """How map-to-map matching searches and when it trusts its answer."""

    model_config = ConfigDict(extra="forbid")

    window_xy: float = Field(0.3, gt=0.0, description="with a prior: search this far around it (m)")
    window_theta: float = Field(math.radians(5.0), gt=0.0, le=math.pi, description="with a prior: search this far around its heading (rad)")
    theta_step: float = Field(math.radians(0.5), gt=0.0, le=0.2, description="fine heading step (rad), refined below it")
    coarse_resolution: float = Field(0.2, gt=0.0, description="cell size of the full search without a prior (m)")
    candidates: int = Field(6, ge=2, le=64, description="distinct coarse peaks followed to the full grid (the best and its rivals)")
    min_overlap_cells: int = Field(300, ge=1, description="refuse a match where fewer cells are known in both maps")
    min_overlap_walls: int = Field(40, ge=0, description="...or where fewer of the moving map's wall cells lie on known reference cells (walls are what can be judged)")
    min_agreement: float = Field(0.85, ge=0.0, le=1.0, description="refuse a match whose agreement (mean of overlapping cells agreeing and walls meeting walls) is lower")
    max_ambiguity: float = Field(0.15, ge=0.0, le=1.0, description="refuse when a distinct runner-up scores within this fraction of the best")
    distinct_xy: float = Field(0.1, gt=0.0, description="a runner-up is distinct when the map lands farther than this away (m; a map sliding along its only wall is ambiguous)...")
    distinct_theta: float = Field(math.radians(3.0), gt=0.0, description="...or turned by more than this (rad)")


@dataclass(frozen=True)
class MapMatch:
    """The best pose of the moving map in the reference's frame, and whether to trust it.

    ``pose`` is None only when nothing could be scored (a map without known
    cells); otherwise it is the best pose found, to be trusted only if
    ``accepted``. ``ambiguity`` is the distinct runner-up's score over the best's.
    """

    pose: Pose2 | None
    score: float
    overlap_cells: int
    agreement: float
    ambiguity: float
    accepted: bool
    reason: str  # "ok", "empty_map", "too_little_overlap", "low_agreement" or "ambiguous"


@dataclass(frozen=True, eq=False)
class _Layers:
    """A map's votes (label image), its counts and the centre of its extent (its frame); for use as
    the reference, float layers of its free, wall, known and near-wall (within one cell) cells and
    the two scoring layers (see ``_volume_peaks``)."""

    image: MapImage
    labels: np.ndarray
    free: int
    walls: int
    centre: np.ndarray
    layers: dict[str, np.ndarray]

    @classmethod
    def of(cls, image: MapImage) -> _Layers:
        """The votes of ``image`` cut to the bounding box of its known cells (less to turn and slide)."""
        labels = np.zeros(image.pixels.shape, np.uint8)
        labels[free_cells(image.pixels)] = _FREE
        labels[occupied_cells(image.pixels)] = _OCCUPIED
        rows, cols = np.flatnonzero(labels.any(axis=1)), np.flatnonzero(labels.any(axis=0))
        if len(rows):
            r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
            labels = labels[r0:r1, c0:c1]
            res = image.resolution
            image = MapImage(image.pixels[r0:r1, c0:c1], res, image.origin_x + c0 * res, image.origin_y + (image.height - r1) * res)
        free, wall = _FREE_LUT[labels], _WALL[labels]
        near_wall = cv2.dilate(wall, _NEIGHBOURS)
        layers = {
            "free": free,
            "wall": wall,
            "known": _KNOWN[labels],
            "near_wall": near_wall,
            # a moving wall cell scores 1 on a wall, 0.5 beside one, -1 on free space away from walls
            "wall_score": np.maximum(wall, 0.5 * near_wall) - free * (1.0 - near_wall),
            # a moving free cell scores -1 on a wall and nothing on free space: rewarding free on free
            # would slide partial maps to wherever they overlap most
            "free_score": -wall,
        }
        x0, y0, x1, y1 = image.extent
        counts = int(np.count_nonzero(labels == _FREE)), int(np.count_nonzero(labels == _OCCUPIED))
        return cls(image, labels, *counts, np.array([(x0 + x1) / 2, (y0 + y1) / 2]), layers)

    @property
    def known(self) -> int:
        return self.free + self.walls

    @property
    def radius_cells(self) -> float:
        return 0.5 * math.hypot(self.image.width, self.image.height)


@dataclass(frozen=True)
class _Peak:
    score: float
    theta: float
    centre: np.ndarray  # where the moving map's centre lands, reference frame

    def pose(self, moving: _Layers) -> Pose2:
        return _pose_for(moving, self.centre, self.theta)

    def distinct_from(self, other: _Peak, config: MapMatchConfig) -> bool:
        far = float(np.hypot(*(self.centre - other.centre))) > config.distinct_xy
        return far or abs(wrap_angle(self.theta - other.theta)) > config.distinct_theta


def match_maps(reference: MapImage, moving: MapImage, prior: Pose2 | None, config: MapMatchConfig) -> MapMatch:
    """The pose mapping ``moving``'s frame into ``reference``'s, searched around ``prior`` when given
    (``config.window_xy`` / ``window_theta``), else over every heading and overlapping shift."""
    ref, mov = _Layers.of(reference), _Layers.of(moving)
    if ref.known == 0 or mov.known == 0:
        return MapMatch(None, 0.0, 0, 0.0, 1.0, False, "empty_map")
    if prior is not None:
        anchor = prior.transform_points(mov.centre[None])[0]
        w = math.ceil(config.window_xy / reference.resolution)
        peaks, best = _search(ref, mov, anchor, _headings(prior.theta, config.window_theta, config.theta_step), w, config, 2, refine=True)
        runner_up = peaks[1].score if len(peaks) > 1 else 0.0
    else:
        best, runner_up = _global_search(ref, mov, config)
    pose = best.pose(mov)
    overlap, walls, agreement = _agreement_at(ref, mov, pose)
    return _decide(best.score, pose, overlap, walls, agreement, runner_up, config)


def map_agreement(reference: MapImage, moving: MapImage, pose: Pose2, min_walls: int = 0) -> tuple[int, float]:
    """Cells known in both maps and how well they agree (``MapMatch.agreement``), ``moving`` placed
    by ``pose``; no search. The overlap counts as 0 (nothing to judge by) when fewer than
    ``min_walls`` of the moving map's wall cells lie on known reference cells."""
    overlap, walls, agreement = _agreement_at(_Layers.of(reference), _Layers.of(moving), pose)
    return (overlap, agreement) if walls >= min_walls else (0, 0.0)


def _agreement_at(ref: _Layers, mov: _Layers, pose: Pose2) -> tuple[int, int, float]:
    """Overlap (cells known in both) and agreement at one pose: the mean of the share of the moving
    map's walls on known reference cells that meet a reference wall within one cell, and of its
    free cells on known reference cells that cross no reference wall. Free on free proves little
    (two partial maps of one room agree there at many poses); walls and what crosses them do.
    Returns the overlap, the moving wall cells on known reference cells and the agreement."""
    anchor = pose.transform_points(mov.centre[None])[0]
    placed = _template(ref, mov, anchor, pose.theta) if ref.known and mov.known else None
    if placed is None:
        return 0, 0, 0.0
    labels, (r0, c0) = placed
    rows, cols = slice(r0, r0 + labels.shape[0]), slice(c0, c0 + labels.shape[1])
    r = {name: _crop(ref.layers[name], rows, cols) for name in ("free", "wall", "known", "near_wall")}
    free, wall = _FREE_LUT[labels], _WALL[labels]
    overlap = int(np.sum(_KNOWN[labels] * r["known"]))
    walls_on_known, free_on_known = float(np.sum(wall * r["known"])), float(np.sum(free * r["known"]))
    if overlap == 0:
        return 0, 0, 0.0
    shares = []
    if walls_on_known:
        shares.append(float(np.sum(wall * r["near_wall"] * r["known"])) / walls_on_known)
    if free_on_known:
        shares.append(1.0 - float(np.sum(free * r["wall"])) / free_on_known)
    return overlap, int(walls_on_known), float(np.mean(shares))


def _global_search(ref: _Layers, mov: _Layers, config: MapMatchConfig) -> tuple[_Peak, float]:
    """Every heading and overlapping shift on the coarse grid, then each distinct peak climbed down
    a pyramid of grids twice as fine each (window: the level above's heading step and 1.5 of its
    cells); returns the best on the full grid and the best distinct rival's score."""
    res = ref.image.resolution
    factors = [max(1, round(config.coarse_resolution / res))]
    while factors[-1] > 1:
        factors.append(factors[-1] // 2)
    levels = [(f, _Layers.of(_downsample(ref.image, f)), _Layers.of(_downsample(mov.image, f))) for f in factors]
    f0, coarse_ref, coarse_mov = levels[0]
    step = _level_step(coarse_mov, f0, config, _RIM_CELLS)
    reach = math.ceil(coarse_ref.radius_cells + coarse_mov.radius_cells) + 1
    # coarse peaks a cell or a step apart are one basin: keep the candidates in distinct ones
    apart = config.model_copy(update={"distinct_xy": max(config.distinct_xy, 2 * f0 * res), "distinct_theta": max(config.distinct_theta, 2 * step)})
    peaks, _ = _search(coarse_ref, coarse_mov, coarse_ref.centre, np.arange(-math.pi, math.pi, step), reach, apart, config.candidates, refine=False)
    refined = []
    for peak in peaks:
        above_factor, above_step, found = f0, step, ([peak], peak)
        for f, level_ref, level_mov in levels[1:] or levels:
            level_step = _level_step(level_mov, f, config)
            w = math.ceil(1.5 * above_factor / f)
            found = _climb(level_ref, level_mov, found[0][0], above_step, level_step, w, config, refine=f == 1)
            above_factor, above_step = f, level_step
        refined.append(found)
    best_peaks, best = max(refined, key=lambda r: r[1].score)
    rivals = [p for found, _ in refined for p in found if p.distinct_from(best, config)]
    return best, max((p.score for p in rivals + best_peaks[1:]), default=0.0)


def _level_step(mov: _Layers, factor: int, config: MapMatchConfig, rim_cells: float = 1.0) -> float:
    """The heading step of a grid level: ``rim_cells`` at the moving map's rim, ``theta_step`` on the full grid."""
    return config.theta_step if factor == 1 else max(config.theta_step, math.atan2(rim_cells, max(mov.radius_cells, 1.0)))


def _climb(
    ref: _Layers, mov: _Layers, start: _Peak, half_theta: float, step: float, w: int, config: MapMatchConfig, refine: bool
) -> tuple[list[_Peak], _Peak]:
    """Windowed searches from a peak of the level above, re-centred while the best lies on the
    window's edge (a coarse heading can be a few steps off its basin)."""
    peak = start
    for _ in range(_CLIMBS):
        peaks, best = _search(ref, mov, peak.centre, _headings(peak.theta, half_theta, step), w, config, 2, refine)
        turned = abs(wrap_angle(peaks[0].theta - peak.theta)) >= half_theta - 0.5 * step
        moved = np.max(np.abs(peaks[0].centre - peak.centre)) >= (w - 0.5) * ref.image.resolution
        if not (turned or moved):
            break
        peak = peaks[0]
    return peaks, best


def _search(
    ref: _Layers, mov: _Layers, anchor: np.ndarray, headings: np.ndarray, w: int, config: MapMatchConfig, k: int, refine: bool
) -> tuple[list[_Peak], _Peak]:
    """Up to ``k`` distinct peaks (best first) and the best, sub-cell refined when ``refine``."""
    peaks, scores = _volume_peaks(ref, mov, anchor, headings, w, config, k)
    return peaks, (_refine(peaks[0], scores, headings, anchor, w, ref.image.resolution) if refine else peaks[0])


def _volume_peaks(
    ref: _Layers, mov: _Layers, anchor: np.ndarray, headings: np.ndarray, w: int, config: MapMatchConfig, k: int
) -> tuple[list[_Peak], np.ndarray]:
    """Score every heading × shift within ±``w`` cells of ``anchor``; greedy distinct peaks.

    Score: per moving wall cell 1 on a reference wall, 0.5 beside one, -1 on reference free space
    away from walls; per moving free cell -1 on a reference wall; the sum over the moving map's
    wall cells (its best possible score). One correlation per term and heading.
    """
    n = 2 * w + 1
    scores = np.zeros((len(headings), n, n), np.float32)
    best_possible = max(mov.walls, 1)
    for h, theta in enumerate(headings):
        placed = _template(ref, mov, anchor, float(theta))
        if placed is None:
            continue
        labels, (r0, c0) = placed
        crop = (slice(r0 - w, r0 + w + labels.shape[0]), slice(c0 - w, c0 + w + labels.shape[1]))
        for name, lut in (("wall_score", _WALL), ("free_score", _FREE_LUT)):
            scores[h] += cv2.matchTemplate(_crop(ref.layers[name], *crop), lut[labels], cv2.TM_CCORR)
    scores /= best_possible
    shifts = (np.arange(n) - w) * ref.image.resolution  # column shift → +x, row shift → -y
    centre_x, centre_y = anchor[0] + shifts[None, :], anchor[1] - shifts[:, None]
    peaks = []
    work = scores.copy()
    for _ in range(k):
        h, i, j = np.unravel_index(int(np.argmax(work)), work.shape)
        if not np.isfinite(work[h, i, j]):
            break
        peak = _Peak(float(scores[h, i, j]), float(headings[h]), np.array([centre_x[0, j], centre_y[i, 0]]))
        peaks.append(peak)
        near_t = np.hypot(centre_x - peak.centre[0], centre_y - peak.centre[1]) <= config.distinct_xy
        turn = (headings - peak.theta + math.pi) % (2.0 * math.pi) - math.pi
        near_r = np.flatnonzero(np.abs(turn) <= config.distinct_theta)
        work[near_r] = np.where(near_t, -np.inf, work[near_r])
    return peaks, scores


def _pose_for(mov: _Layers, centre: np.ndarray, theta: float) -> Pose2:
    """The pose turning the moving map by ``theta`` with its centre landing on ``centre``."""
    c, s = math.cos(theta), math.sin(theta)
    mx, my = mov.centre
    return Pose2(float(centre[0] - (c * mx - s * my)), float(centre[1] - (s * mx + c * my)), theta)


def _template(ref: _Layers, mov: _Layers, anchor: np.ndarray, theta: float):
    """The moving map turned by ``theta`` with its centre at ``anchor``, on the reference's pixel grid:
    its label image and the reference pixel of its top-left cell; None if no cell is known."""
    pose = _pose_for(mov, anchor, theta)
    x0, y0, x1, y1 = mov.image.extent
    world = pose.transform_points(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
    r = ref.image
    cols = (world[:, 0] - r.origin_x) / r.resolution - 0.5
    rows = r.height - 0.5 - (world[:, 1] - r.origin_y) / r.resolution
    c0, c1 = math.floor(cols.min() + 0.5), math.ceil(cols.max() - 0.5)
    r0, r1 = math.floor(rows.min() + 0.5), math.ceil(rows.max() - 0.5)
    th, tw = r1 - r0 + 1, c1 - c0 + 1
    placement = MapImage(np.empty((th, tw), np.uint8), r.resolution, r.origin_x + c0 * r.resolution, r.origin_y + (r.height - 1 - r1) * r.resolution)
    matrix = pixel_affine(mov.image, placement, pose)
    labels = cv2.warpAffine(mov.labels, matrix, (tw, th), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT, borderValue=_ABSTAIN)
    if not labels.any():
        return None
    return labels, (r0, c0)


def _crop(layer: np.ndarray, rows: slice, cols: slice) -> np.ndarray:
    """``layer[rows, cols]`` with zeros (abstaining cells) where the window leaves the layer."""
    out = np.zeros((rows.stop - rows.start, cols.stop - cols.start), np.float32)
    h, w = layer.shape
    r_a, r_b = max(rows.start, 0), min(rows.stop, h)
    c_a, c_b = max(cols.start, 0), min(cols.stop, w)
    if r_a < r_b and c_a < c_b:
        out[r_a - rows.start : r_b - rows.start, c_a - cols.start : c_b - cols.start] = layer[r_a:r_b, c_a:c_b]
    return out


def _refine(peak: _Peak, scores: np.ndarray, headings: np.ndarray, anchor: np.ndarray, w: int, res: float) -> _Peak:
    """Sub-cell and sub-step optimum by a parabola through the peak and its neighbours on each axis."""
    h = int(np.argmin(np.abs(headings - peak.theta)))
    i = round((anchor[1] - peak.centre[1]) / res) + w
    j = round((peak.centre[0] - anchor[0]) / res) + w
    dh = _vertex(scores[h - 1, i, j], scores[h, i, j], scores[h + 1, i, j]) if 0 < h < len(headings) - 1 else 0.0
    di = _vertex(scores[h, i - 1, j], scores[h, i, j], scores[h, i + 1, j]) if 0 < i < scores.shape[1] - 1 else 0.0
    dj = _vertex(scores[h, i, j - 1], scores[h, i, j], scores[h, i, j + 1]) if 0 < j < scores.shape[2] - 1 else 0.0
    step = float(headings[1] - headings[0]) if len(headings) > 1 else 0.0
    return _Peak(peak.score, wrap_angle(peak.theta + dh * step), peak.centre + np.array([dj * res, -di * res]))


def _vertex(left: float, mid: float, right: float) -> float:
    """Offset of the parabola's vertex through three equally spaced samples, within ±0.5."""
    curvature = left - 2.0 * mid + right
    if curvature >= 0.0:
        return 0.0
    return float(np.clip(0.5 * (left - right) / curvature, -0.5, 0.5))


def _headings(centre: float, half: float, step: float) -> np.ndarray:
    n = math.floor(half / step + 1e-9)
    return centre + step * np.arange(-n, n + 1)


def _decide(score: float, pose: Pose2, overlap: int, walls: int, agreement: float, runner_up: float, config: MapMatchConfig) -> MapMatch:
    ambiguity = min(1.0, max(0.0, runner_up / score)) if score > 0 else 1.0
    if overlap < config.min_overlap_cells or walls < config.min_overlap_walls:
        reason = "too_little_overlap"
    elif agreement < config.min_agreement:
        reason = "low_agreement"
    elif ambiguity >= 1.0 - config.max_ambiguity:
        reason = "ambiguous"
    else:
        reason = "ok"
    return MapMatch(pose, score, overlap, agreement, ambiguity, reason == "ok", reason)


def _downsample(image: MapImage, factor: int) -> MapImage:
    """A trinary map ``factor`` times coarser: a block is occupied if any cell is, free if half its cells are."""
    if factor == 1:
        return image
    h, w = image.height, image.width
    pad_r, pad_c = -h % factor, -w % factor
    free = np.pad(free_cells(image.pixels), ((0, pad_r), (0, pad_c)))
    occ = np.pad(occupied_cells(image.pixels), ((0, pad_r), (0, pad_c)))
    shape = ((h + pad_r) // factor, factor, (w + pad_c) // factor, factor)
    occ_block = occ.reshape(shape).any(axis=(1, 3))
    free_block = free.reshape(shape).mean(axis=(1, 3)) >= 0.5
    pixels = np.full(occ_block.shape, UNKNOWN, np.uint8)
    pixels[free_block] = FREE
    pixels[occ_block] = OCCUPIED
    return MapImage(pixels, image.resolution * factor, image.origin_x, image.origin_y - pad_r * image.resolution)
