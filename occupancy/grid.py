"""Log-odds occupancy grid: scans rasterised at given poses by vectorised ray casting.

The grid knows nothing of SLAM: callers hand it sensor poses and scans (or
world-frame ray endpoints) and export a map_server :class:`MapImage`.

Every grid lives on one world lattice: cell ``(i, j)`` covers
``[i·res, (i+1)·res) × [j·res, (j+1)·res)``. Maps exported by any two grids of
the same resolution are therefore pixel-aligned by their origins alone, and a
grid can grow in any direction without moving existing content.

Ray casting (:meth:`OccupancyGrid.insert_points`) walks every ray of a scan at
once with numpy: each ray is sampled at steps of at most one cell along its
major axis (an 8-connected digital line, like Bresenham) and all samples get
one clamped log-odds update through a single fancy-indexed write, which
updates a cell crossed by many rays once. Endpoint cells are then restored and
hit cells receive their occupied update, so a scan never clears its own hits.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from common.types import Pose2, Scan
from occupancy.map_image import (
    FREE,
    FREE_THRESH,
    OCCUPIED,
    OCCUPIED_THRESH,
    UNKNOWN,
    MapImage,
)

#: Minimum number of cells added on a side when the grid grows (amortises reallocation).
_GROWTH_MIN_CELLS = 128
#: A ray origin's offset within its cell is kept this far below 1: the samples ``offset + k·step`` are
#: float32, whose spacing stays below 2⁻¹² up to 2048 cells, so a sample never rounds across its cell's
#: edge (with the largest float32 below 1, 0.99999994 + 1 rounds to 2 and a cell is skipped). The origin
#: moves by at most 2⁻¹² of a cell.
_BELOW_ONE = np.float32(1.0 - 2.0**-12)


class GridError(ValueError):
    """Input the grid cannot rasterise (bad shapes, non-finite poses, a runaway map size)."""


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


class GridConfig(BaseModel):
    """Occupancy grid settings (probabilities are turned into log-odds increments)."""

    model_config = ConfigDict(extra="forbid")

    resolution: float = Field(0.05, gt=0.0, description="cell size in metres")
    max_usable_range: float | None = Field(
        30.0,
        gt=0.0,
        description="readings at or beyond this range are cut to it and only clear free space "
        "(Gmapping's maxUrange; the thesis' swarm uses 0.4) [m]; None = each scan's range_max",
    )
    p_hit: float = Field(0.7, gt=0.5, lt=1.0, description="occupancy probability of an observed endpoint")
    p_miss: float = Field(0.4, gt=0.0, lt=0.5, description="occupancy probability of a cell a ray passes through")
    clamp_min: float = Field(0.12, gt=0.0, lt=0.5, description="lower clamp of a cell's probability")
    clamp_max: float = Field(0.97, gt=0.5, lt=1.0, description="upper clamp of a cell's probability")
    occupied_thresh: float = Field(OCCUPIED_THRESH, gt=0.0, lt=1.0, description="trinary export: occupied above")
    free_thresh: float = Field(FREE_THRESH, gt=0.0, lt=1.0, description="trinary export: free below")
    mark_no_return_free_to: float | None = Field(
        None,
        gt=0.0,
        description="beams without a return (+inf or >= range_max) clear free space up to this "
        "range (capped by the usable range); None = such beams are ignored",
    )
    padding: float = Field(0.5, ge=0.0, description="unknown border (m) around the observed area on export")
    max_cells: int = Field(200_000_000, gt=0, description="refuse to grow beyond this many cells")

    @model_validator(mode="after")
    def _thresholds_reachable(self) -> GridConfig:
        if not self.clamp_min < self.free_thresh < 0.5 < self.occupied_thresh < self.clamp_max:
            raise ValueError(
                "need clamp_min < free_thresh < 0.5 < occupied_thresh < clamp_max, got "
                f"{self.clamp_min}, {self.free_thresh}, {self.occupied_thresh}, {self.clamp_max}"
            )
        return self


class OccupancyGrid:
    """A log-odds grid that grows as rays reach beyond its current bounds.

    ``log_odds`` is stored in image orientation (row 0 = max y), so the
    allocated array lines up with a :class:`MapImage` of :attr:`extent`.
    """

    def __init__(self, config: GridConfig | None = None) -> None:
        self.config = config or GridConfig()
        c = self.config
        self._res = c.resolution
        self._l_hit = np.float32(_logit(c.p_hit))
        self._l_miss = np.float32(_logit(c.p_miss))
        self._l_min = np.float32(_logit(c.clamp_min))
        self._l_max = np.float32(_logit(c.clamp_max))
        self._log_odds = np.zeros((0, 0), np.float32)
        self._col0 = 0  # lattice column of array column 0
        self._row_bottom = 0  # lattice row (y index) of the bottom array row
        self._observed: tuple[int, int, int, int] | None = None  # lattice (ix0, iy0, ix1, iy1), inclusive
        self.scans_inserted = 0
        self.rays_inserted = 0

    # --- state ------------------------------------------------------------
    @property
    def resolution(self) -> float:
        return self._res

    @property
    def is_empty(self) -> bool:
        """True until a ray has been inserted."""
        return self._observed is None

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """World bounds ``(x_min, y_min, x_max, y_max)`` of the allocated array."""
        h, w = self._log_odds.shape
        r = self._res
        return (self._col0 * r, self._row_bottom * r, (self._col0 + w) * r, (self._row_bottom + h) * r)

    @property
    def observed_extent(self) -> tuple[float, float, float, float] | None:
        """World bounds of every cell a ray has touched, or None for an empty grid."""
        if self._observed is None:
            return None
        ix0, iy0, ix1, iy1 = self._observed
        r = self._res
        return (ix0 * r, iy0 * r, (ix1 + 1) * r, (iy1 + 1) * r)

    @property
    def log_odds(self) -> np.ndarray:
        """Read-only view of the allocated log-odds array (row 0 = max y; 0 = unknown)."""
        view = self._log_odds.view()
        view.flags.writeable = False
        return view

    def probabilities(self) -> np.ndarray:
        """Occupancy probability of every allocated cell (0.5 = never observed)."""
        return 1.0 / (1.0 + np.exp(-self._log_odds))

    # --- insertion --------------------------------------------------------
    def insert_scan(self, pose: Pose2, scan: Scan, sensor_offset: Pose2 | None = None) -> int:
        """Rasterise ``scan`` taken from robot ``pose`` (sensor at ``sensor_offset`` in the robot frame).

        Returns the number of rays inserted. NaN, -inf, zero and below-``range_min``
        readings are ignored; readings without a return (+inf or ``>= range_max``)
        are ignored unless ``mark_no_return_free_to`` is set.
        """
        sensor = pose if sensor_offset is None else pose.compose(sensor_offset)
        if not (math.isfinite(sensor.x) and math.isfinite(sensor.y) and math.isfinite(sensor.theta)):
            raise GridError(f"sensor pose must be finite, got {sensor}")
        ranges = np.asarray(scan.ranges, dtype=float)
        use = scan.valid_mask()
        hit = use
        if self.config.mark_no_return_free_to is not None:
            with np.errstate(invalid="ignore"):
                no_return = (ranges == np.inf) | (np.isfinite(ranges) & (ranges >= scan.range_max))
            ranges = np.where(no_return, self.config.mark_no_return_free_to, ranges)
            use = use | no_return
        max_range = self.config.max_usable_range
        if max_range is None and math.isfinite(scan.range_max) and scan.range_max > 0:
            max_range = scan.range_max
        lengths = ranges[use]
        hit = hit[use]
        if max_range is not None:
            hit = hit & (lengths < max_range)
            lengths = np.minimum(lengths, max_range)
        angles = sensor.theta + scan.angles[use]
        return self._insert(
            sensor.x, sensor.y, sensor.x + lengths * np.cos(angles), sensor.y + lengths * np.sin(angles), hit
        )

    def insert_points(
        self,
        origin_xy,
        endpoints_xy,
        hit_mask=None,
        max_range: float | None = None,
    ) -> int:
        """Cast rays from ``origin_xy`` to each of the N×2 world ``endpoints_xy``.

        Cells along a ray become more likely free, up to but excluding its
        endpoint cell; the endpoint cell becomes more likely occupied when
        ``hit_mask`` (default all True) marks it a real return. Rays at or
        beyond ``max_range`` (default ``config.max_usable_range``) are cut to it
        and only clear. Each cell gets at most one free and one occupied update
        per call, and no ray of a call clears a cell holding any of its
        endpoints. Rows with non-finite coordinates are skipped. Returns the
        number of rays inserted.
        """
        origin = np.asarray(origin_xy, dtype=float).reshape(-1)
        ends = np.asarray(endpoints_xy, dtype=float)
        if origin.shape != (2,) or not np.isfinite(origin).all():
            raise GridError(f"ray origin must be two finite coordinates, got {origin_xy!r}")
        if ends.ndim != 2 or ends.shape[1] != 2:
            raise GridError(f"endpoints must be an N×2 array, got shape {ends.shape}")
        hit = np.ones(len(ends), bool) if hit_mask is None else np.asarray(hit_mask, dtype=bool)
        if hit.shape != (len(ends),):
            raise GridError(f"hit_mask must have one entry per endpoint ({len(ends)}), got shape {hit.shape}")
        finite = np.isfinite(ends).all(axis=1)
        if not finite.all():
            ends, hit = ends[finite], hit[finite]
        max_range = self.config.max_usable_range if max_range is None else max_range
        if max_range is not None:
            delta = ends - origin
            dist = np.hypot(delta[:, 0], delta[:, 1])
            far = dist >= max_range
            if far.any():
                ends = ends.copy()
                ends[far] = origin + delta[far] * (max_range / dist[far])[:, None]
                hit = hit & ~far

        return self._insert(origin[0], origin[1], ends[:, 0], ends[:, 1], hit)

    def _insert(self, ox: float, oy: float, ex: np.ndarray, ey: np.ndarray, hit: np.ndarray) -> int:
        """Insert finite rays from ``(ox, oy)`` to ``(ex, ey)``, already cut to the usable range."""
        if len(ex) == 0:
            return 0
        r = self._res
        ix0, ix1 = math.floor(min(ex.min(), ox) / r), math.floor(max(ex.max(), ox) / r)
        iy0, iy1 = math.floor(min(ey.min(), oy) / r), math.floor(max(ey.max(), oy) / r)
        self._ensure_cells(ix0 - 1, iy0 - 1, ix1 + 1, iy1 + 1)
        self._mark_observed(ix0, iy0, ix1, iy1)
        # Array-local cell coordinates, computed as MapImage.world_to_cell does for this origin.
        x0, y0 = self._col0 * r, self._row_bottom * r
        self._cast((ox - x0) / r, (oy - y0) / r, (ex - x0) / r, (ey - y0) / r, hit)
        self.scans_inserted += 1
        self.rays_inserted += len(ex)
        return len(ex)

    def _cast(self, ox: float, oy: float, ex: np.ndarray, ey: np.ndarray, hit: np.ndarray) -> None:
        """Update cells along rays ``(ox, oy) → (ex, ey)`` given in array-local cell units (all ≥ 0)."""
        h, w = self._log_odds.shape
        base = (h - 1) * w  # flat index of the bottom-left cell; rows count down from the top

        # Samples k = 0..n-1 at ≤ 1 cell steps along the major axis; the endpoint itself is k = n.
        # They are float32 offsets from the origin cell's corner (half the memory traffic, error far
        # below a cell; the first sample is exactly the origin cell); indices are np.intp, since
        # numpy's fancy indexing converts anything narrower first.
        dx, dy = ex - ox, ey - oy
        n = np.ceil(np.maximum(np.abs(dx), np.abs(dy))).astype(np.intp)
        div = np.maximum(n, 1)
        k = np.arange(int(n.sum()), dtype=np.int32)
        k -= np.repeat((np.cumsum(n) - n).astype(np.int32), n)
        k = k.astype(np.float32)
        col0, row0 = math.floor(ox), math.floor(oy)
        fx, fy = (min(np.float32(v), _BELOW_ONE) for v in (ox - col0, oy - row0))
        t = np.repeat((dx / div).astype(np.float32), n)
        t *= k
        t += fx
        free = np.floor(t, out=t).astype(np.intp)  # column offsets
        t = np.repeat((dy / div).astype(np.float32), n)
        t *= k
        t += fy
        np.floor(t, out=t)
        t *= np.float32(-w)
        free += t.astype(np.intp)
        free += base - row0 * w + col0
        ends = base - ey.astype(np.intp) * w + ex.astype(np.intp)

        # A fancy-indexed write computes every duplicate index from the same old value, so a cell
        # crossed by many rays is updated once. Endpoint cells are then put back, so no ray of this
        # scan clears them, and hit cells get their single occupied update from that old value.
        flat = self._log_odds.reshape(-1)
        before = flat[ends]
        cleared = flat[free]
        cleared += self._l_miss
        flat[free] = np.maximum(cleared, self._l_min, out=cleared)
        flat[ends] = before
        flat[ends[hit]] = np.minimum(before[hit] + self._l_hit, self._l_max)

    # --- growth -------------------------------------------------------------
    def _mark_observed(self, ix0: int, iy0: int, ix1: int, iy1: int) -> None:
        if self._observed is not None:
            a0, b0, a1, b1 = self._observed
            ix0, iy0, ix1, iy1 = min(ix0, a0), min(iy0, b0), max(ix1, a1), max(iy1, b1)
        self._observed = (ix0, iy0, ix1, iy1)

    def _ensure_cells(self, ix0: int, iy0: int, ix1: int, iy1: int) -> None:
        """Grow the array to hold lattice cells ``[ix0, ix1] × [iy0, iy1]`` without moving content."""
        h, w = self._log_odds.shape
        c0, r0 = self._col0, self._row_bottom
        if h and w and ix0 >= c0 and iy0 >= r0 and ix1 < c0 + w and iy1 < r0 + h:
            return
        if h and w:
            need = (min(ix0, c0), min(iy0, r0), max(ix1, c0 + w - 1), max(iy1, r0 + h - 1))
        else:
            need = (ix0, iy0, ix1, iy1)
        mx = max(_GROWTH_MIN_CELLS, w // 2)
        my = max(_GROWTH_MIN_CELLS, h // 2)
        padded = (
            need[0] - (mx if need[0] < c0 or not w else 0),
            need[1] - (my if need[1] < r0 or not h else 0),
            need[2] + (mx if need[2] >= c0 + w or not w else 0),
            need[3] + (my if need[3] >= r0 + h or not h else 0),
        )
        for nx0, ny0, nx1, ny1 in (padded, need):
            new_w, new_h = nx1 - nx0 + 1, ny1 - ny0 + 1
            if new_w * new_h <= self.config.max_cells:
                break
        else:
            r = self._res
            raise GridError(
                f"grid would need {new_w}×{new_h} cells to cover x ∈ [{need[0] * r:.1f}, {(need[2] + 1) * r:.1f}] m, "
                f"y ∈ [{need[1] * r:.1f}, {(need[3] + 1) * r:.1f}] m (max_cells={self.config.max_cells})"
            )
        grown = np.zeros((new_h, new_w), np.float32)
        if h and w:
            top = ny1 - (r0 + h - 1)  # rows added above the old content
            left = c0 - nx0
            grown[top : top + h, left : left + w] = self._log_odds
        self._log_odds = grown
        self._col0, self._row_bottom = nx0, ny0

    # --- export -----------------------------------------------------------
    def to_map_image(self, bounds: tuple[float, float, float, float] | None = None) -> MapImage:
        """Trinary map_server image (free 254 / occupied 0 / unknown 205).

        ``bounds`` ``(x_min, y_min, x_max, y_max)`` in metres is snapped outwards
        to the lattice; by default the observed area plus ``config.padding``.
        Cells outside the allocated grid are unknown.
        """
        r = self._res
        if bounds is None:
            if self._observed is None:
                raise GridError("the grid is empty: no rays were inserted, so there is no map to export")
            pad = math.ceil(self.config.padding / r - 1e-9)
            ix0, iy0, ix1, iy1 = self._observed
            ix0, iy0, ix1, iy1 = ix0 - pad, iy0 - pad, ix1 + pad + 1, iy1 + pad + 1
        else:
            try:
                x_min, y_min, x_max, y_max = (float(v) for v in bounds)
            except (TypeError, ValueError):
                raise GridError(f"bounds must be (x_min, y_min, x_max, y_max), got {bounds!r}") from None
            if not all(map(math.isfinite, (x_min, y_min, x_max, y_max))) or x_max <= x_min or y_max <= y_min:
                raise GridError(f"bounds must be finite (x_min, y_min, x_max, y_max) with max > min, got {bounds!r}")
            ix0, iy0 = math.floor(x_min / r + 1e-9), math.floor(y_min / r + 1e-9)
            ix1, iy1 = math.ceil(x_max / r - 1e-9), math.ceil(y_max / r - 1e-9)  # exclusive
            if (ix1 - ix0) * (iy1 - iy0) > self.config.max_cells:
                raise GridError(f"bounds {bounds!r} need more than max_cells={self.config.max_cells} cells")
        out_w, out_h = ix1 - ix0, iy1 - iy0
        pixels = np.full((out_h, out_w), UNKNOWN, np.uint8)

        h, w = self._log_odds.shape
        c0, r0 = self._col0, self._row_bottom
        ox0, oy0 = max(ix0, c0), max(iy0, r0)  # overlap in lattice cells, exclusive upper ends
        ox1, oy1 = min(ix1, c0 + w), min(iy1, r0 + h)
        if ox1 > ox0 and oy1 > oy0:
            src = self._log_odds[r0 + h - oy1 : r0 + h - oy0, ox0 - c0 : ox1 - c0]
            dst = pixels[iy1 - oy1 : iy1 - oy0, ox0 - ix0 : ox1 - ix0]
            dst[src > _logit(self.config.occupied_thresh)] = OCCUPIED
            dst[src < _logit(self.config.free_thresh)] = FREE
        return MapImage(pixels, r, ix0 * r, iy0 * r)


def rasterise(
    poses: Iterable[Pose2],
    scans: Iterable[Scan],
    config: GridConfig | None = None,
    sensor_offset: Pose2 | None = None,
    bounds: tuple[float, float, float, float] | None = None,
) -> MapImage:
    """Trinary map of ``scans`` inserted at the matching ``poses`` (one pose per scan)."""
    grid = OccupancyGrid(config)
    poses, scans = list(poses), list(scans)
    if len(poses) != len(scans):
        raise GridError(f"need one pose per scan, got {len(poses)} poses and {len(scans)} scans")
    for pose, scan in zip(poses, scans):
        grid.insert_scan(pose, scan, sensor_offset)
    return grid.to_map_image(bounds)
