"""Planar scan registration on KISS-ICP's point-to-point ICP and voxel hash map.

KISS-ICP works on 3-D points; planar scans are lifted to z = 0 and the 4×4 result is
projected back onto SE(2). Fitness (inlier fraction) and the information matrix of
the alignment are computed here, on a k-d tree of the map's points, because
KISS-ICP's Python API returns only the pose.

The bindings used are KISS-ICP's private ``kiss_icp.pybind`` ones (the public
pipeline is 3-D and deskews); pyproject pins the versions that expose them and
``tests/test_kiss_icp_api.py`` fails by name when they change.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property, partial

import numpy as np
from kiss_icp.pybind import kiss_icp_pybind
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial import cKDTree

from common.types import Pose2


class RegistrationConfig(BaseModel):
    """ICP settings shared by the odometry front end and loop-closure verification."""

    model_config = ConfigDict(extra="forbid")

    voxel_size: float = Field(0.1, gt=0, description="voxel edge of the local map [m]")
    max_points_per_voxel: int = Field(10, ge=1, description="points kept per voxel of the local map")
    scan_voxel_size: float = Field(0.05, ge=0, description="down-sampling of the query scan [m]; 0 = off")
    max_iterations: int = Field(100, ge=1, description="ICP iterations at most")
    convergence: float = Field(1e-4, gt=0, description="ICP stops when an update moves the pose less than this")
    correspondence_distance: float = Field(0.5, gt=0, description="max point-to-point distance during ICP [m]")
    kernel: float = Field(0.1, gt=0, description="Geman-McClure kernel scale of KISS-ICP's ICP [m]")
    inlier_distance: float = Field(0.1, gt=0, description="distance under which a point counts as an inlier [m]")
    min_fitness: float = Field(0.45, ge=0, le=1, description="inlier fraction below which a registration fails")
    min_points: int = Field(20, ge=3, description="fewer usable points than this: registration fails")
    sigma_floor: float = Field(0.005, gt=0, description="minimum point-to-line residual standard deviation [m]")
    normal_neighbours: int = Field(6, ge=3, description="map points whose spread gives a wall's normal")
    effective_points: float = Field(
        4.0, gt=0, description="independent points a match is worth: residuals of one scan are correlated, so the "
        "information does not grow with the point count (calibrated: chi2/dof of matches against ground truth)"
    )


@dataclass(frozen=True, eq=False)
class Alignment:
    """Outcome of one registration: ``pose`` of the scan frame in the map frame.

    The information matrix is computed on first use: most scans become no keyframe and
    most loop-closure attempts fail, and neither needs it. It is computed on the map's
    k-d tree of the registration (a tree is replaced, never changed, when the map
    changes), so it is the same whenever it is asked for.
    """

    pose: Pose2
    fitness: float
    ok: bool
    compute_information: Callable[[], np.ndarray] = field(default=lambda: np.zeros((3, 3)), repr=False)

    @cached_property
    def information(self) -> np.ndarray:
        """3×3, in the scan frame (GTSAM's Pose2 tangent space)."""
        return self.compute_information()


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
    order = np.lexsort((keys[:, 1], keys[:, 0]))  # stable: a voxel's points keep the scan order
    grouped = keys[order]
    first = np.ones(len(order), bool)
    first[1:] = (grouped[1:] != grouped[:-1]).any(axis=1)
    return points[np.sort(order[first])]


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
            # a tree lives for a few queries only: the unbalanced, uncompacted build is half the time
            self._tree = cKDTree(pts if len(pts) else np.zeros((1, 2)) + np.inf, balanced_tree=False, compact_nodes=False)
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

    def refine(
        self, points: np.ndarray, target: PointMap, guess: Pose2, correspondence_distance: float | None = None,
        kernel: float | None = None,
    ) -> Pose2:
        """ICP alone, without the fitness: ``guess`` moved onto ``target`` (unmoved when there is too little to match)."""
        cfg = self.config
        if len(points) < cfg.min_points or target.empty():
            return guess
        result = self._icp._align_points_to_map(
            points=kiss_icp_pybind._Vector3dVector(lift(points)),
            voxel_map=target.voxel_map,
            initial_guess=pose_to_matrix(guess),
            max_correspondance_distance=correspondence_distance or cfg.correspondence_distance,
            kernel=kernel or cfg.kernel,
        )
        return matrix_to_pose(np.asarray(result))

    def align(
        self,
        points: np.ndarray,
        target: PointMap,
        guess: Pose2,
        correspondence_distance: float | None = None,
        kernel: float | None = None,
    ) -> Alignment:
        """ICP from ``guess`` and the fitness of its result (see :class:`Alignment`)."""
        cfg = self.config
        if len(points) < cfg.min_points or target.empty():
            return Alignment(guess, 0.0, False)
        pose = self.refine(points, target, guess, correspondence_distance, kernel)
        tree = target.tree()
        dist, _ = tree.query(pose.transform_points(points), distance_upper_bound=cfg.inlier_distance)
        fitness = float(np.isfinite(dist).mean())  # the inlier fraction
        return Alignment(pose, fitness, fitness >= cfg.min_fitness, partial(self.information, points, tree, pose))

    def information(self, points: np.ndarray, tree: cKDTree, pose: Pose2) -> np.ndarray:
        """Information matrix of ``points`` placed at ``pose`` against the map points of ``tree``.

        Point-to-line: each inlier's residual is its distance to the wall through its
        map neighbours, along that wall's normal ``nᵢ``, so its Jacobian
        ``Jᵢ = nᵢᵀ [I₂ | perp(pᵢ)]`` carries no information along the wall and a
        corridor leaves its axis unconstrained. The information is the mean
        ``JᵢᵀJᵢ`` times ``effective_points``, over σ² (the residuals' RMS, floored),
        in the scan frame.
        """
        cfg = self.config
        if tree.n < cfg.normal_neighbours or not len(points):
            return np.zeros((3, 3))
        world = pose.transform_points(points)
        dist, idx = tree.query(world, k=cfg.normal_neighbours)
        inlier = dist[:, 0] < cfg.inlier_distance  # the nearest neighbour decides, as distance_upper_bound does
        normals, residuals, ok = self._normals(tree, world[inlier], idx[inlier])
        p = points[inlier][ok]
        if len(p) < 3:
            return np.zeros((3, 3))
        c, si = math.cos(pose.theta), math.sin(pose.theta)
        n = normals[ok] @ np.array([[c, -si], [si, c]])  # the normals in the scan frame
        jac = np.column_stack((n, n[:, 1] * p[:, 0] - n[:, 0] * p[:, 1]))  # nᵀ [I | perp(p)]
        sigma = max(cfg.sigma_floor, float(np.sqrt(np.mean(residuals[ok] ** 2))))
        return jac.T @ jac / len(p) * min(cfg.effective_points, len(p)) / sigma**2

    @staticmethod
    def _normals(tree: cKDTree, world: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit wall normals at ``world`` points from their map neighbours ``idx`` in ``tree``, the
        point-to-line residuals, and which points have a line-like neighbourhood."""
        nb = tree.data[idx]  # (N, k, 2)
        centre = nb.mean(axis=1)
        d = nb - centre[:, None, :]
        sxx, syy, sxy = (d[..., 0] ** 2).mean(axis=1), (d[..., 1] ** 2).mean(axis=1), (d[..., 0] * d[..., 1]).mean(axis=1)
        # closed-form eigen-decomposition of each 2×2 scatter matrix: the normal is the minor axis
        half_gap = np.sqrt(((sxx - syy) / 2) ** 2 + sxy**2)
        minor, major = (sxx + syy) / 2 - half_gap, (sxx + syy) / 2 + half_gap
        angle = 0.5 * np.arctan2(2 * sxy, sxx - syy) + np.pi / 2
        normals = np.column_stack((np.cos(angle), np.sin(angle)))
        residuals = np.einsum("ni,ni->n", world - centre, normals)
        line_like = minor <= 0.25 * major
        return normals, residuals, line_like
