"""A small synthetic world for SLAM tests: a room with a few boxes, scans by exact ray casting."""

from __future__ import annotations

import math

import numpy as np

from common.types import Odometry, Pose2, Scan

#: 10 m × 6 m room with three boxes: walls as segments (x0, y0, x1, y1).
ROOM = [(-5.0, -3.0, 5.0, -3.0), (5.0, -3.0, 5.0, 3.0), (5.0, 3.0, -5.0, 3.0), (-5.0, 3.0, -5.0, -3.0)]


def box(cx: float, cy: float, w: float, h: float) -> list[tuple[float, float, float, float]]:
    x0, x1, y0, y1 = cx - w / 2, cx + w / 2, cy - h / 2, cy + h / 2
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


WALLS = np.array(ROOM + box(-2.0, 1.0, 0.8, 0.6) + box(1.5, -1.2, 0.5, 1.0) + box(3.0, 1.8, 1.2, 0.4))


def cast(pose: Pose2, angles: np.ndarray, walls: np.ndarray = WALLS, max_range: float = 30.0) -> np.ndarray:
    """Exact ranges from ``pose`` along robot-frame ``angles`` (inf where nothing is hit)."""
    a = angles + pose.theta
    dx, dy = np.cos(a)[:, None], np.sin(a)[:, None]
    x0, y0, x1, y1 = (walls[:, i][None, :] for i in range(4))
    ex, ey = x1 - x0, y1 - y0
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((x0 - pose.x) * ey - (y0 - pose.y) * ex) / den
        u = ((x0 - pose.x) * dy - (y0 - pose.y) * dx) / den
    t = np.where((np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf)
    r = t.min(axis=1)
    return np.where(r < max_range, r, np.inf)


def scan_at(pose: Pose2, stamp: float, beams: int = 360, noise: float = 0.0, rng: np.random.Generator | None = None) -> Scan:
    inc = 2 * math.pi / beams
    angles = -math.pi + inc * np.arange(beams)
    r = cast(pose, angles)
    if noise and rng is not None:
        r = r + rng.normal(0.0, noise, r.shape)
    return Scan(stamp, r, -math.pi, inc, 0.1, 30.0)


def loop_path(steps: int = 120) -> list[Pose2]:
    """A closed loop around the room's middle, counter-clockwise, heading along the path."""
    poses = []
    for i in range(steps + 1):
        s = 2 * math.pi * i / steps
        x, y = 3.2 * math.cos(s), 2.0 * math.sin(s)
        heading = math.atan2(2.0 * math.cos(s), -3.2 * math.sin(s))
        poses.append(Pose2(x, y, heading))
    return poses


def drifting_odometry(truth: list[Pose2], rng: np.random.Generator, bias: float = 0.01, noise: float = 0.01) -> list[Pose2]:
    """Odometry that accumulates a rotational bias and noise proportional to motion."""
    odom = [Pose2(0.0, 0.0, 0.0)]
    for a, b in zip(truth[:-1], truth[1:]):
        m = a.between(b)
        d = math.hypot(m.x, m.y)
        noisy = Pose2(m.x + rng.normal(0, noise * d), m.y + rng.normal(0, noise * d), m.theta + bias * d + rng.normal(0, noise * d))
        odom.append(odom[-1].compose(noisy))
    start = truth[0]
    return [start.compose(p) for p in odom]


def stream(truth: list[Pose2], odom: list[Pose2], dt: float = 0.2, noise: float = 0.005, seed: int = 0):
    """Interleaved Odometry and Scan items as a log reader yields them."""
    rng = np.random.default_rng(seed)
    for i, (t, o) in enumerate(zip(truth, odom)):
        stamp = 100.0 + i * dt
        yield Odometry(stamp, o)
        yield scan_at(t, stamp, noise=noise, rng=rng)


def write_carmen(path, truth: list[Pose2], odom: list[Pose2], dt: float = 0.2, extra_lines: dict[int, str] | None = None) -> None:
    """A CARMEN log of ODOM + FLASER 181 (1° over the front 180°) lines; ``extra_lines`` go before line i."""
    angles = np.radians(np.arange(-90, 91))
    lines = ["# synthetic room log"]
    for i, (t, o) in enumerate(zip(truth, odom)):
        if extra_lines and i in extra_lines:
            lines.append(extra_lines[i])
        stamp = 100.0 + i * dt
        r = cast(t, angles)
        r = np.where(np.isfinite(r), r, 81.91)
        lines.append(f"ODOM {o.x:.6f} {o.y:.6f} {o.theta:.6f} 0 0 0 {stamp:.6f} test {stamp:.6f}")
        ranges = " ".join(f"{v:.3f}" for v in r)
        lines.append(f"FLASER 181 {ranges} {o.x:.6f} {o.y:.6f} {o.theta:.6f} {o.x:.6f} {o.y:.6f} {o.theta:.6f} {stamp:.6f} test {stamp:.6f}")
    path.write_text("\n".join(lines) + "\n")
