"""The map image every component exchanges, with ROS map_server PGM + YAML I/O.

Conventions (map_server, ``mode: trinary``): free = 254, occupied = 0,
unknown = 205; row 0 is the top (max-y) edge; ``origin`` is the world pose of
the lower-left corner of the lower-left pixel. Merged maps are grey images and
keep every level in 0..255.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from common.files import remove_old_versions, write_new_version, write_text

FREE = 254
OCCUPIED = 0
UNKNOWN = 205

#: map_server's default thresholds, written into every YAML we produce.
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196


class MapFormatError(ValueError):
    """A map file that map_server would not load (or that we cannot)."""


@dataclass(frozen=True, eq=False)
class MapImage:
    """An occupancy image placed in the world frame.

    Invariant: ``pixels`` is a C-contiguous uint8 array of shape (height, width).
    """

    pixels: np.ndarray
    resolution: float
    origin_x: float
    origin_y: float

    def __post_init__(self) -> None:
        px = np.ascontiguousarray(self.pixels)
        if px.ndim != 2 or px.dtype != np.uint8:
            raise ValueError(f"MapImage pixels must be a 2-D uint8 array, got {px.dtype} {px.shape}")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"resolution must be positive, got {self.resolution}")
        object.__setattr__(self, "pixels", px)

    @property
    def height(self) -> int:
        return self.pixels.shape[0]

    @property
    def width(self) -> int:
        return self.pixels.shape[1]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """World bounds ``(x_min, y_min, x_max, y_max)``."""
        return (
            self.origin_x,
            self.origin_y,
            self.origin_x + self.width * self.resolution,
            self.origin_y + self.height * self.resolution,
        )

    @classmethod
    def blank(cls, x_min: float, y_min: float, x_max: float, y_max: float, resolution: float, value: int = UNKNOWN) -> MapImage:
        """An all-``value`` image covering at least the given world bounds."""
        width = max(1, int(math.ceil((x_max - x_min) / resolution - 1e-9)))
        height = max(1, int(math.ceil((y_max - y_min) / resolution - 1e-9)))
        return cls(np.full((height, width), value, np.uint8), resolution, x_min, y_min)

    def world_to_cell(self, x, y):
        """World coordinates → (row, col) integer indices (may fall outside the image)."""
        col = np.floor((np.asarray(x) - self.origin_x) / self.resolution).astype(np.int64)
        row = self.height - 1 - np.floor((np.asarray(y) - self.origin_y) / self.resolution).astype(np.int64)
        return row, col

    def cell_to_world(self, row, col):
        """(row, col) → world coordinates of the cell centre."""
        x = self.origin_x + (np.asarray(col) + 0.5) * self.resolution
        y = self.origin_y + (self.height - 1 - np.asarray(row) + 0.5) * self.resolution
        return x, y

    def value_at(self, x: float, y: float) -> int | None:
        """Pixel at a world point, or None outside the image."""
        row, col = self.world_to_cell(x, y)
        if 0 <= row < self.height and 0 <= col < self.width:
            return int(self.pixels[row, col])
        return None

    # --- map_server files -------------------------------------------------
    def save(self, yaml_path: str | Path) -> Path:
        """Write ``<name>.<n>.pgm`` and ``<name>.yaml`` naming it relatively, as one atomic pair.

        Each save writes a new image version, then replaces the YAML, then
        removes the versions before the previous one (``common.files``): a reader
        never sees a new image beside old metadata, and one that has just read
        the old YAML still finds its image. A save that fails half-way leaves
        the old pair whole.
        """
        yaml_path = Path(yaml_path)
        if yaml_path.suffix not in (".yaml", ".yml"):
            yaml_path = yaml_path.with_suffix(".yaml")
        pgm_path = yaml_path.with_suffix(".pgm")
        ok, pgm = cv2.imencode(".pgm", self.pixels)
        if not ok:
            raise OSError(f"could not encode {pgm_path}")
        image = write_new_version(pgm_path, pgm.tobytes())
        meta = {
            "image": image.name,
            "mode": "trinary",
            "resolution": float(self.resolution),
            "origin": [float(self.origin_x), float(self.origin_y), 0.0],
            "negate": 0,
            "occupied_thresh": OCCUPIED_THRESH,
            "free_thresh": FREE_THRESH,
        }
        write_text(yaml_path, yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))  # names the new PGM
        remove_old_versions(pgm_path)
        return yaml_path

    @classmethod
    def load(cls, yaml_path: str | Path) -> MapImage:
        """Read a map_server YAML and its image (``negate`` honoured; yaw must be 0)."""
        yaml_path = Path(yaml_path)
        try:
            meta = yaml.safe_load(yaml_path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise MapFormatError(f"{yaml_path}: {exc}") from exc
        if not isinstance(meta, dict):
            raise MapFormatError(f"{yaml_path}: not a map_server YAML mapping")
        try:
            image = yaml_path.parent / str(meta["image"])
            resolution = float(meta["resolution"])
            origin = [float(v) for v in meta["origin"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise MapFormatError(f"{yaml_path}: missing or bad field ({exc})") from exc
        if len(origin) != 3:
            raise MapFormatError(f"{yaml_path}: origin must be [x, y, yaw]")
        if abs(origin[2]) > 1e-9:
            raise MapFormatError(f"{yaml_path}: rotated map origins (yaw={origin[2]}) are not supported")
        pixels = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE)
        if pixels is None:
            raise MapFormatError(f"{yaml_path}: cannot read image {image}")
        if int(meta.get("negate", 0)):
            pixels = 255 - pixels
        return cls(pixels, resolution, origin[0], origin[1])
