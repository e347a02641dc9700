"""An animated GIF of a run: the robots moving on the true arena, and every robot's global map growing.

``FrameRecorder`` goes into ``sim.runner.run`` and keeps, every ``interval``
simulated seconds, each robot's true and estimated pose and a reference to its
global map (map images are replaced, never changed in place, so a reference is
a snapshot). After the run each frame becomes a grid of tiles: the true arena
with every robot's true trail (the square is where it is now), then each
robot's global map on the arena's canvas with its estimated trail.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from common.files import write_bytes
from common.types import Pose2
from graphslam.trajectory import Trajectory
from occupancy.canvas import resample_onto
from occupancy.map_image import UNKNOWN, MapImage
from occupancy.render import FIGURE_LONG_SIDE, render_map
from occupancy.transform import transform_map
from sim.frame_measures import estimate_in_world, has_own_frame
from sim.map_figures import robot_colours
from sim.runner import RunResult

#: most frames an animation gets; longer runs space their frames out
MAX_FRAMES = 150
#: shortest frame spacing [s]: the protocol's map update interval, below which maps barely change
MIN_INTERVAL = 2.0
#: display time of one frame [ms]
FRAME_MS = 100


def frame_interval(duration: float) -> float:
    """Frame spacing for a run of ``duration`` simulated seconds: 2 s, or wider to stay within MAX_FRAMES."""
    return max(MIN_INTERVAL, duration / MAX_FRAMES)


@dataclass(frozen=True, eq=False)
class Frame:
    stamp: float
    truth: list[Pose2]
    estimates: list[Pose2]
    global_maps: list[MapImage | None]


class FrameRecorder:
    """Snapshots of the swarm every ``interval`` simulated seconds (``sim.runner.FrameSink``)."""

    def __init__(self, interval: float) -> None:
        if not interval > 0:
            raise ValueError(f"frame interval must be positive, got {interval}")
        self.interval = interval
        self.frames: list[Frame] = []
        self._next = 0.0

    def due(self, stamp: float) -> bool:
        return stamp >= self._next

    def add(self, stamp: float, truth: list[Pose2], estimates: list[Pose2], global_maps: list[MapImage | None]) -> None:
        self.frames.append(Frame(stamp, list(truth), list(estimates), list(global_maps)))
        while self._next <= stamp:
            self._next += self.interval


def render_frame(result: RunResult, frame: Frame, scale: int) -> np.ndarray:
    """One BGR frame: the tiles of ``frame`` in a grid, ``scale`` pixels per cell."""
    canvas = result.truth_map
    colours = robot_colours(result.robots)
    dt = result.duration / result.steps
    removed = {
        r.robot_id for r in result.robots if r.removed_at_step is not None and r.removed_at_step * dt <= frame.stamp
    }
    truth_trails = {
        r.name: _trail(r.truth, frame.stamp, frame.truth[i])
        for i, r in enumerate(result.robots)
        if r.robot_id not in removed
    }
    tiles = [
        render_map(canvas, truth_trails, scale=scale, scale_bar=False, legend=False,
                   colours={r.name: colours[r.robot_id] for r in result.robots},
                   title=f"{result.scenario} seed {result.seed}: true arena, t = {frame.stamp:.0f} s")
    ]
    for i, robot in enumerate(result.robots):
        image, now = frame.global_maps[i], frame.estimates[i]
        if has_own_frame(robot):  # frames: unknown: from the robot's frame onto the arena
            image = transform_map(image, robot.frame_origin) if image is not None else None
            now = robot.frame_origin.compose(now)
        pixels = resample_onto(image, canvas) if image is not None else np.full(canvas.pixels.shape, UNKNOWN, np.uint8)
        shown = MapImage(pixels, canvas.resolution, canvas.origin_x, canvas.origin_y)
        state = "removed" if robot.robot_id in removed else "global map"
        tiles.append(
            render_map(shown, {robot.name: _trail(estimate_in_world(robot), frame.stamp, now)}, scale=scale,
                       scale_bar=False, legend=False, colours={robot.name: colours[robot.robot_id]},
                       title=f"{robot.name} {state}")
        )
    return _grid(tiles)


def tile_scale(result: RunResult, long_side: int = FIGURE_LONG_SIDE) -> int:
    """Pixels per cell that make the grid of tiles at least ``long_side`` pixels on its long side."""
    cols, rows = _grid_shape(len(result.robots) + 1)
    canvas = result.truth_map
    return max(1, math.ceil(long_side / max(cols * canvas.width, rows * canvas.height)))


def write_animation(result: RunResult, frames: list[Frame], path: str | Path) -> Path:
    """Every frame, rendered, as an endlessly looping GIF at ``path``."""
    if not frames:
        raise ValueError("no frames to animate")
    scale = tile_scale(result)
    palette = _palette(list(robot_colours(result.robots).values()))
    images = [
        Image.fromarray(render_frame(result, f, scale)[:, :, ::-1]).quantize(palette=palette, dither=Image.Dither.NONE)
        for f in frames
    ]
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=FRAME_MS, loop=0)
    return write_bytes(path, buffer.getvalue())


def _palette(colours: list[tuple[int, int, int]]) -> Image.Image:
    """One GIF palette for every frame: the robots' colours exactly, then evenly spaced greys (the maps,
    the text). Far faster than an adaptive palette per frame."""
    entries = [c[::-1] for c in colours[:128]] + [(0, 0, 0), (255, 255, 255)]
    greys = np.linspace(0, 255, 256 - len(entries)).round().astype(int)
    image = Image.new("P", (1, 1))
    image.putpalette([v for rgb in entries for v in rgb] + [int(g) for g in greys for _ in range(3)])
    return image


def _trail(trajectory: Trajectory, stamp: float, now: Pose2) -> np.ndarray:
    """``trajectory``'s x, y up to ``stamp``, then the pose at ``stamp``."""
    upto = trajectory.poses[trajectory.stamps <= stamp, :2]
    return np.vstack([upto, [[now.x, now.y]]])


def _grid_shape(count: int) -> tuple[int, int]:
    cols = math.ceil(math.sqrt(count))
    return cols, math.ceil(count / cols)


def _grid(tiles: list[np.ndarray]) -> np.ndarray:
    cols, rows = _grid_shape(len(tiles))
    h, w = tiles[0].shape[:2]
    out = np.full((rows * h, cols * w, 3), 255, np.uint8)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, cols)
        out[r * h : (r + 1) * h, c * w : (c + 1) * w] = tile
    return out
