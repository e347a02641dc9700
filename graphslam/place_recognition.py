"""Place recognition: which past keyframe's place is the robot in, when its estimate is metres off.

A loop-closure search around the estimate covers a few metres. After a long loop
the drift is larger than any such window, and the place must be found by what it
looks like. Each keyframe is described by a polar occupancy raster of the scans
around it (a 2D scan context, after Kim and Kim 2018): ``rings`` × ``sectors``
cells over ``range`` metres, 1 where any point falls, in the keyframe's own frame.
The keyframe's scan is joined by its ``keyframes`` predecessors, placed at their
estimates relative to it, so that a lidar seeing only ahead describes the place
around it.

A query is compared with every eligible past keyframe in two steps:

1. The *ring key*, each ring's share of occupied cells, does not change when the
   robot turns; the ``shortlist`` keyframes whose ring keys are closest go on.
2. Their rasters are compared at every sector shift: the distance is the mean
   cosine distance of the columns where both rasters have points. The best shift
   is the heading of the query relative to the candidate. When the caller knows
   the relative heading to within a tolerance, only the shifts within it count: a
   corridor looks nearly the same from both ends, and its best shift is as often
   the reversed one as the right one.

The best candidates and their relative headings are only hypotheses: the loop
closer verifies each with a correlative search and ICP against the candidate's
submap, and holds it back until a second keyframe confirms it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class PlaceRecognitionConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="look for revisited places beyond the loop-closure search window")
    rings: int = Field(20, ge=2, description="radial cells of a place descriptor")
    sectors: int = Field(60, ge=8, description="angular cells of a place descriptor")
    range: float = Field(20.0, gt=0, description="radius a place descriptor covers [m]")
    keyframes: int = Field(5, ge=0, description="predecessors whose scans join a keyframe's descriptor")
    shortlist: int = Field(10, ge=1, description="keyframes compared in full after the ring-key comparison")
    candidates: int = Field(2, ge=1, description="best plausible places verified per recognition")
    max_distance: float = Field(0.5, gt=0, le=1, description="places farther than this descriptor distance are no match")
    translation_window: float = Field(
        6.0, gt=0, description="correlative search around a recognised place [m]: as wide as the loop closures' "
        "largest window, since along a corridor the most alike place can be metres from the one revisited"
    )
    heading_window: float = Field(0.2, gt=0, description="same, around the descriptor's heading [rad]")


@dataclass(frozen=True, slots=True)
class Place:
    keyframe: int
    heading: float  # the query's heading relative to the keyframe's [rad]
    distance: float  # descriptor distance, 0 (identical) .. 1


class PlaceIndex:
    """Descriptors of the keyframes so far, and the query against them. A descriptor is kept as its
    occupied cells (a byte each) and its ring key: about 1.3 KB per keyframe."""

    def __init__(self, config: PlaceRecognitionConfig) -> None:
        self.config = config
        self._size = 0
        self._cells = np.zeros((64, config.rings, config.sectors), bool)
        self._keys = np.zeros((64, config.rings), np.float32)

    def __len__(self) -> int:
        return self._size

    def describe(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Occupied cells (rings × sectors) and ring key of ``points`` (N×2, in the place's frame)."""
        c = self.config
        r = np.hypot(points[:, 0], points[:, 1])
        inside = r < c.range
        ring = (r[inside] * (c.rings / c.range)).astype(int)
        angle = np.arctan2(points[inside, 1], points[inside, 0])
        sector = ((angle + math.pi) * (c.sectors / (2 * math.pi))).astype(int) % c.sectors
        cells = np.zeros((c.rings, c.sectors), bool)
        cells[ring, sector] = True
        return cells, cells.mean(axis=1, dtype=np.float32)

    def add(self, points: np.ndarray) -> None:
        """Describe the next keyframe by ``points`` (its scan and its predecessors', in its frame)."""
        if self._size == len(self._keys):  # grow by doubling: adding stays O(1) amortised
            self._cells, self._keys = (np.concatenate((a, np.zeros_like(a))) for a in (self._cells, self._keys))
        self._cells[self._size], self._keys[self._size] = self.describe(points)
        self._size += 1

    def query(
        self, i: int, eligible: np.ndarray, expected: np.ndarray | None = None, tolerance: float = math.pi
    ) -> list[Place]:
        """The places among keyframes ``eligible`` that look most like keyframe ``i``'s, best first: at most
        ``shortlist``, none farther than ``max_distance``. ``expected``: keyframe ``i``'s heading relative to
        each eligible one [rad], known to within ``tolerance``; only the headings within it are compared."""
        c = self.config
        eligible = np.asarray(eligible, int)
        raster, occupied = _unit_columns(self._cells[i])
        if len(eligible) == 0 or not occupied.any():
            return []
        key = self._keys[i]
        gap = np.linalg.norm(self._keys[eligible] - key, axis=1)
        order = np.argsort(gap, kind="stable")[: c.shortlist]
        shortlist = eligible[order]
        rasters, occupieds = _unit_columns(self._cells[shortlist])
        # similarity at every shift s: column j of the query against column j + s of the candidate
        spectrum = np.fft.rfft(rasters, axis=2) * np.conj(np.fft.rfft(raster, axis=1))[None]
        similarity = np.fft.irfft(spectrum.sum(axis=1), n=c.sectors, axis=1)
        both = np.rint(np.fft.irfft(
            np.fft.rfft(occupieds, axis=1) * np.conj(np.fft.rfft(occupied))[None], n=c.sectors, axis=1
        ))  # columns occupied in both, at every shift
        distance = np.where(both >= 1, 1.0 - similarity / np.maximum(both, 1.0), 1.0)
        # the query's column j is the candidate's j + s: the query is turned by s sectors
        turns = (np.arange(c.sectors) * (2 * math.pi / c.sectors) + math.pi) % (2 * math.pi) - math.pi
        if expected is not None:
            off = np.abs(np.remainder(turns[None, :] - np.asarray(expected)[order, None] + math.pi, 2 * math.pi) - math.pi)
            distance = np.where(off <= tolerance, distance, 1.0)
        shift = np.argmin(distance, axis=1)
        best = distance[np.arange(len(shortlist)), shift]
        heading = turns[shift]
        places = [
            Place(int(shortlist[i]), float(heading[i]), float(best[i]))
            for i in np.argsort(best, kind="stable")
            if best[i] <= c.max_distance
        ]
        return places


def _unit_columns(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Occupied cells (…, rings, sectors) as float32 columns of unit norm (empty ones stay 0), and which
    columns are occupied (1.0 / 0.0)."""
    raster = cells.astype(np.float32)
    norms = np.linalg.norm(raster, axis=-2)
    occupied = norms > 0
    return raster / np.where(occupied, norms, np.float32(1.0))[..., None, :], occupied.astype(np.float32)
