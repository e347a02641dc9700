"""Ray casting vectorised over all ray origins, beams and occluders at once.

For a fan of evenly spaced beams (a lidar sweep, a ring of proximity sensors)
each segment or disc is first reduced to the beams whose bearing falls inside
the angle it subtends from the ray origin, so the exact intersection is
computed for a few beams per obstacle instead of every beam against every
obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geometry import EPS, GeometryError, cross, point_segment_distances


@dataclass(frozen=True)
class Fan:
    """``count`` beams at bearings ``angle_min + k * increment`` in the sensor frame."""

    angle_min: float
    increment: float
    count: int

    def __post_init__(self) -> None:
        if self.count < 1 or not self.increment > 0 or self.increment * (self.count - 1) >= math.tau:
            raise GeometryError(f"a fan needs >= 1 beam and 0 < increment, spanning < 2π: {self}")

    @property
    def angles(self) -> np.ndarray:
        return self.angle_min + self.increment * np.arange(self.count)


@dataclass(frozen=True, eq=False)
class Occluders:
    """What rays stop at: segments ``(M, 4)`` and discs ``(C, 3)`` = (x, y, radius).

    ``*_owner`` holds, per element, the id of the robot whose body it is (-1 for
    arena walls), so that a robot's own sensors can ignore its own body.
    """

    segments: np.ndarray
    segment_owner: np.ndarray
    discs: np.ndarray
    disc_owner: np.ndarray

    @classmethod
    def walls(cls, segments: np.ndarray) -> Occluders:
        return cls(segments, np.full(len(segments), -1), np.empty((0, 3)), np.empty(0, dtype=int))

    def with_bodies(
        self,
        segments: np.ndarray | None = None,
        segment_owner: np.ndarray | None = None,
        discs: np.ndarray | None = None,
        disc_owner: np.ndarray | None = None,
    ) -> Occluders:
        """These occluders plus robot bodies (given as segments or as discs)."""
        seg, seg_own, dsc, dsc_own = self.segments, self.segment_owner, self.discs, self.disc_owner
        if segments is not None and len(segments):
            seg, seg_own = np.vstack((seg, segments)), np.concatenate((seg_own, segment_owner))
        if discs is not None and len(discs):
            dsc, dsc_own = np.vstack((dsc, discs)), np.concatenate((dsc_own, disc_owner))
        return Occluders(seg, seg_own, dsc, dsc_own)


def cast_fans(
    origins: np.ndarray,
    headings: np.ndarray,
    fan: Fan,
    occluders: Occluders,
    max_range: float,
    source_ids: np.ndarray | None = None,
) -> np.ndarray:
    """Range of every beam of a fan cast from each origin.

    ``origins`` ``(R, 2)`` and ``headings`` ``(R,)`` place one fan per source;
    ``source_ids`` ``(R,)`` names the robot each fan belongs to, whose own body
    is then transparent to it. Returns ``(R, fan.count)`` distances, ``inf``
    where a beam meets nothing within ``max_range``.

    A beam whose bearing lies inside the arc an obstacle subtends is known to
    hit it, so the range follows from one cosine: ``c / cos(phi - psi)`` for a
    segment at signed distance ``c`` along its normal of bearing ``psi``, and
    ``b - sqrt(b² - |w|² + rho²)`` with ``b = |w| cos(phi - centre bearing)`` for a disc.
    """
    origins = np.asarray(origins, dtype=float).reshape(-1, 2)
    headings = np.asarray(headings, dtype=float).reshape(-1)
    n_src = len(origins)
    ids = np.full(n_src, -2) if source_ids is None else np.asarray(source_ids)
    bearing = (headings[:, None] + fan.angles[None, :]).ravel()  # world bearing of every ray
    ranges = np.full(n_src * fan.count, np.inf)

    # every (source, obstacle) pair in reach is computed on its own, the others not at all
    seg = occluders.segments
    if len(seg):
        src, m = np.nonzero(
            (point_segment_distances(origins, seg) <= max_range) & (occluders.segment_owner[None, :] != ids[:, None])
        )
        e = seg[:, 2:4] - seg[:, 0:2]
        w0 = seg[m, 0:2] - origins[src]
        offset = (w0[:, 0] * -e[m, 1] + w0[:, 1] * e[m, 0]) / np.hypot(e[:, 0], e[:, 1])[m]
        facing = np.abs(offset) > EPS  # a beam cannot meet a segment its origin lies on the line of
        src, m, w0, offset = src[facing], m[facing], w0[facing], offset[facing]
        w1 = seg[m, 2:4] - origins[src]
        a0 = np.arctan2(w0[:, 1], w0[:, 0])
        span = np.arctan2(cross(w0, w1), np.einsum("...i,...i", w0, w1))  # signed angle a0 → a1
        start = np.where(span >= 0, a0, a0 + span) - headings[src]
        pair, ray = _beams_in_arcs(start, np.abs(span), src, fan)
        if len(pair):
            normal = np.arctan2(e[:, 0], -e[:, 1])  # bearing of the unit normal (-ey, ex) / |e|
            t = offset[pair] / np.cos(bearing[ray] - normal[m[pair]])
            ok = t > 0
            np.minimum.at(ranges, ray[ok], t[ok])

    dsc = occluders.discs
    if len(dsc):
        w = dsc[None, :, 0:2] - origins[:, None, :]  # (R, C, 2)
        dist = np.hypot(w[..., 0], w[..., 1])
        radius = np.broadcast_to(dsc[:, 2], dist.shape)
        usable = (dist > radius) & (dist - radius <= max_range) & (occluders.disc_owner[None, :] != ids[:, None])
        src, c = np.nonzero(usable)
        d, rho, wc = dist[src, c], dsc[c, 2], w[src, c]
        half = np.arcsin(np.clip(rho / d, 0.0, 1.0))
        centre = np.arctan2(wc[:, 1], wc[:, 0])
        pair, ray = _beams_in_arcs(centre - half - headings[src], 2.0 * half, src, fan)
        if len(pair):
            b = d[pair] * np.cos(bearing[ray] - centre[pair])
            t = b - np.sqrt(np.maximum(b * b - d[pair] * d[pair] + rho[pair] ** 2, 0.0))
            ok = t > 0
            np.minimum.at(ranges, ray[ok], t[ok])

    ranges[ranges > max_range] = np.inf
    return ranges.reshape(n_src, fan.count)


def _beams_in_arcs(start: np.ndarray, span: np.ndarray, source: np.ndarray, fan: Fan) -> tuple[np.ndarray, np.ndarray]:
    """(pair, ray) index pairs for every beam whose bearing lies in ``[start, start + span]``.

    ``start`` and ``span`` are arcs in the frame of their ``source``; ``pair``
    indexes them, ``ray`` is ``source * fan.count + beam``. An arc may wrap past
    the end of the fan, so it is cut into at most two beam intervals.
    """
    lo_angle = np.mod(start - fan.angle_min, math.tau)
    hi_angle = lo_angle + span
    tol = EPS * fan.count
    # interval i is arc i up to the fan's end, interval n + i its part wrapped past it
    lo = np.concatenate((np.ceil(lo_angle / fan.increment - tol), np.zeros_like(lo_angle))).astype(np.int64)
    hi = np.concatenate((np.floor(hi_angle / fan.increment + tol), np.floor((hi_angle - math.tau) / fan.increment + tol)))
    hi = np.minimum(hi, fan.count - 1).astype(np.int64)
    counts = np.maximum(hi - lo + 1, 0)
    arc = np.arange(len(start))
    first = np.cumsum(counts) - counts  # where each interval's beams start in the output
    offset = np.concatenate((source, source)) * fan.count + lo - first
    ray = np.repeat(offset, counts) + np.arange(first[-1] + counts[-1] if len(counts) else 0)
    return np.repeat(np.concatenate((arc, arc)), counts), ray
