"""Plane geometry on numpy arrays: polygons, their edges and unions, point and segment tests.

Polygons are ``(K, 2)`` vertex rings, segments ``(M, 4)`` rows ``(x0, y0, x1, y1)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

EPS = 1e-9
"""Relative tolerance of the intersection tests (beams grazing a segment end)."""


class GeometryError(ValueError):
    """Degenerate input: a polygon, rectangle or beam fan that cannot exist."""


def regular_polygon(centre: Sequence[float], radius: float, sides: int = 6, rotation: float = 0.0) -> np.ndarray:
    """Vertices (counter-clockwise) of a regular polygon; vertex 0 at ``rotation`` rad from +x."""
    if sides < 3 or radius <= 0:
        raise GeometryError(f"a regular polygon needs >= 3 sides and a positive radius, got {sides}, {radius}")
    a = rotation + math.tau * np.arange(sides) / sides
    return np.column_stack((centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)))


def rectangle(centre: Sequence[float], size: Sequence[float], rotation: float = 0.0) -> np.ndarray:
    """Vertices (counter-clockwise) of a ``size = (width along x, height along y)`` rectangle turned by ``rotation``."""
    w, h = float(size[0]) / 2.0, float(size[1]) / 2.0
    if w <= 0 or h <= 0:
        raise GeometryError(f"rectangle size must be positive, got {tuple(size)}")
    corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
    c, s = math.cos(rotation), math.sin(rotation)
    return corners @ np.array([[c, s], [-s, c]]) + np.asarray(centre, dtype=float)


def polygon_edges(vertices: np.ndarray) -> np.ndarray:
    """The closed ring's edges as ``(K, 4)`` segments."""
    v = np.asarray(vertices, dtype=float)
    return np.hstack((v, np.roll(v, -1, axis=0)))


def points_in_polygon(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Even-odd test of ``(N, 2)`` points against one closed ring (boundary points: either side)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    v = np.asarray(vertices, dtype=float)
    x0, y0 = v[:, 0], v[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    px, py = p[:, :1], p[:, 1:]
    straddles = (y0 > py) != (y1 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
    return (np.count_nonzero(straddles & (px < x_cross), axis=1) % 2) == 1


def point_segment_distances(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """``(N, M)`` Euclidean distances from each point to each segment."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    px, py = p[:, :1], p[:, 1:]
    ax, ay = segments[:, 0], segments[:, 1]
    ex, ey = segments[:, 2] - ax, segments[:, 3] - ay
    wx, wy = px - ax, py - ay
    t = np.clip((wx * ex + wy * ey) / np.maximum(ex * ex + ey * ey, 1e-300), 0.0, 1.0)
    return np.hypot(wx - t * ex, wy - t * ey)


def segments_cross(a: np.ndarray, b: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """``(N, M)``: whether segment ``a[n] → b[n]`` crosses or touches ``segments[m]``."""
    a = np.asarray(a, dtype=float).reshape(-1, 1, 2)
    d = np.asarray(b, dtype=float).reshape(-1, 1, 2) - a
    p, e = segments[None, :, 0:2], segments[None, :, 2:4] - segments[None, :, 0:2]
    w = p - a
    denom = cross(d, e)
    parallel = np.abs(denom) < EPS
    safe = np.where(parallel, 1.0, denom)
    t = cross(w, e) / safe
    u = cross(w, d) / safe
    return ~parallel & (t >= -EPS) & (t <= 1 + EPS) & (u >= -EPS) & (u <= 1 + EPS)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The z components of the cross products of ``(..., 2)`` vectors."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def union_boundary(polygons: Sequence[np.ndarray]) -> np.ndarray:
    """Boundary segments of the union of closed rings.

    Every edge is split where other rings' edges cross it; a piece is kept when
    its midpoint lies inside no other ring. Rings that should join (a room and
    its passage) must overlap rather than share an edge.
    """
    edges = [polygon_edges(p) for p in polygons]
    kept = []
    for i, own in enumerate(edges):
        others = [e for j, e in enumerate(edges) if j != i]
        cutters = np.vstack(others) if others else np.empty((0, 4))
        for seg in own:
            for piece in _split(seg, cutters):
                mid = (piece[:2] + piece[2:]) / 2.0
                if not any(points_in_polygon(mid[None], polygons[j])[0] for j in range(len(polygons)) if j != i):
                    kept.append(piece)
    return np.array(kept, dtype=float).reshape(-1, 4)


def _split(seg: np.ndarray, cutters: np.ndarray) -> list[np.ndarray]:
    """``seg`` cut at its crossings with ``cutters`` (pieces shorter than 1e-9 m dropped)."""
    p, e = seg[:2], seg[2:] - seg[:2]
    q, f = cutters[:, :2], cutters[:, 2:] - cutters[:, :2]
    denom = e[0] * f[:, 1] - e[1] * f[:, 0]
    ok = np.abs(denom) > EPS
    w = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, 0] * f[:, 1] - w[:, 1] * f[:, 0]) / denom
        u = (w[:, 0] * e[1] - w[:, 1] * e[0]) / denom
    hit = ok & (t > EPS) & (t < 1 - EPS) & (u >= -EPS) & (u <= 1 + EPS)
    ts = np.concatenate(([0.0], np.sort(t[hit]), [1.0]))
    length = float(np.hypot(*e))
    return [
        np.concatenate((p + t0 * e, p + t1 * e)) for t0, t1 in zip(ts[:-1], ts[1:]) if (t1 - t0) * length > 1e-9
    ]
