"""Planar scan registration on KISS-ICP's point-to-point ICP and voxel hash map.

KISS-ICP works on 3-D points; planar scans are lifted to z = 0 and the 4×4 result is
projected back onto SE(2). Fitness (inlier fraction) and the information matrix of
the alignment are computed here, on a k-d tree of the map's points, because
KISS-ICP's Python API returns only the pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from kiss_icp.pybind import kiss_icp_pybind
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial import cKDTree

from common.types import Pose2


class RegistrationConfig(BaseModel):
    """ICP settings shared by the odometry front end and loop-closure verification."""

    model_config = ConfigDict(extra="forbid")

    voxel_size: float = Field(0.1, gt=0, description="voxel edge of the local map [m]")
    max_points_per_voxel: int = Field(10, ge=1)
    scan_voxel_size: float = Field(0.05, ge=0, description="down-sampling of the query scan [m]; 0 = off")
    max_iterations: int = Field(100, ge=1)
    convergence: float = Field(1e-4, gt=0)
    correspondence_distance: float = Field(0.5, gt=0, description="max point-to-point distance during ICP [m]")
    kernel: float = Field(0.1, gt=0, description="Geman-McClure kernel scale of KISS-ICP's ICP [m]")
    inlier_distance: float = Field(0.1, gt=0, description="distance under which a point counts as an inlier [m]")
    min_fitness: float = Field(0.45, ge=0, le=1, description="inlier fraction below which a registration fails")
    min_points: int = Field(20, ge=3, description="fewer usable points than this: registration fails")
    sigma_floor: float = Field(0.02, gt=0, description="minimum point residual standard deviation [m]")
    covariance_scale: float = Field(3.0, gt=0, description="inflation of the ICP covariance (ICP is overconfident)")


@dataclass(frozen=True, slots=True)
class Alignment:
    """Outcome of one registration: ``pose`` of the scan frame in the map frame."""

    pose: Pose2
    fitness: float
    information: np.ndarray  # 3×3, in the scan frame (GTSAM's Pose2 tangent space)
    ok: bool


def lift(points: np.ndarray) -> np.ndarray:
    """N×2 → N×3 with z = 0."""
    return np.column_stack((points, np.zeros(len(points))))


def pose_to_matrix(pose: Pose2) -> np.ndarray:
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = [pose.x, pose.y]
    return m


def matrix_to_pose(m: np.ndarray) -> Pose2:
    return Pose2(float(m[0, 3]), float(m[1, 3]), math.atan2(m[1, 0], m[0, 0]))


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point per occupied voxel (the first), keeping the scan order."""
    if voxel <= 0 or len(points) == 0:
        return points
    keys = np.floor(points / voxel).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


class PointMap:
    """A KISS-ICP voxel hash map of planar points plus a lazily rebuilt k-d tree."""

    def __init__(self, config: RegistrationConfig, radius: float) -> None:
        self._config = config
        self._map = kiss_icp_pybind._VoxelHashMap(
            voxel_size=config.voxel_size,
            max_distance=radius,
            max_points_per_voxel=config.max_points_per_voxel,
        )
        self._tree: cKDTree | None = None

    @property
    def voxel_map(self):
        return self._map

    def empty(self) -> bool:
        return self._map._empty()

    def clear(self) -> None:
        self._map._clear()
        self._tree = None

    def add(self, points_world: np.ndarray) -> None:
        if len(points_world):
            self._map._add_points(kiss_icp_pybind._Vector3dVector(lift(points_world)))
            self._tree = None

    def update(self, points_local: np.ndarray, pose: Pose2) -> None:
        """Add a scan taken at ``pose`` and drop voxels farther than the radius from it."""
        self._map._update(kiss_icp_pybind._Vector3dVector(lift(points_local)), pose_to_matrix(pose))
        self._tree = None

    def points(self) -> np.ndarray:
        """The map's points, N×2."""
        return np.asarray(self._map._point_cloud()).reshape(-1, 3)[:, :2]

    def tree(self) -> cKDTree:
        if self._tree is None:
            pts = self.points()
            self._tree = cKDTree(pts if len(pts) else np.zeros((1, 2)) + np.inf)
        return self._tree


class Registrar:
    """Aligns scans (N×2, sensor frame) to a :class:`PointMap`."""

    def __init__(self, config: RegistrationConfig) -> None:
        self.config = config
        self._icp = kiss_icp_pybind._Registration(
            max_num_iterations=config.max_iterations,
            convergence_criterion=config.convergence,
            max_num_threads=1,
        )

    def prepare(self, points: np.ndarray) -> np.ndarray:
        return voxel_downsample(points, self.config.scan_voxel_size)

    def align(
        self,
        points: np.ndarray,
        target: PointMap,
        guess: Pose2,
        correspondence_distance: float | None = None,
        kernel: float | None = None,
    ) -> Alignment:
        cfg = self.config
        if len(points) < cfg.min_points or target.empty():
            return Alignment(guess, 0.0, np.zeros((3, 3)), False)
        result = self._icp._align_points_to_map(
            points=kiss_icp_pybind._Vector3dVector(lift(points)),
            voxel_map=target.voxel_map,
            initial_guess=pose_to_matrix(guess),
            max_correspondance_distance=correspondence_distance or cfg.correspondence_distance,
            kernel=kernel or cfg.kernel,
        )
        pose = matrix_to_pose(np.asarray(result))
        fitness, information = self.evaluate(points, target, pose)
        return Alignment(pose, fitness, information, fitness >= cfg.min_fitness)

    def evaluate(self, points: np.ndarray, target: PointMap, pose: Pose2) -> tuple[float, np.ndarray]:
        """Inlier fraction and information matrix of ``points`` placed at ``pose``.

        The information is the point-to-point Gauss-Newton Hessian in the scan frame,
        ``Σ Jᵢᵀ Jᵢ / σ²`` with ``Jᵢ = [I₂ | perp(pᵢ)]``, σ the inlier residual RMS
        (floored), divided by ``covariance_scale``.
        """
        cfg = self.config
        dist, _ = target.tree().query(pose.transform_points(points), distance_upper_bound=cfg.inlier_distance)
        inlier = np.isfinite(dist)
        fitness = float(inlier.mean()) if len(points) else 0.0
        p = points[inlier]
        if len(p) < 3:
            return fitness, np.zeros((3, 3))
        sigma = max(cfg.sigma_floor, float(np.sqrt(np.mean(dist[inlier] ** 2))))
        px, py = p[:, 0], p[:, 1]
        n = float(len(p))
        h = np.array(
            [
                [n, 0.0, -py.sum()],
                [0.0, n, px.sum()],
                [-py.sum(), px.sum(), float(np.sum(px * px + py * py))],
            ]
        )
        return fitness, h / (sigma * sigma * cfg.covariance_scale)
