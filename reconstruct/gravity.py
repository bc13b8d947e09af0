"""Gravity alignment: the frame the completion network expects (y up, floor at y = 0).

The up direction starts from the cameras (handheld and head-mounted scans are captured
roughly upright, so the cameras' -y axes average to about "up"), is refined on the fused
surface's horizontal patches (floor, ceiling, table tops) and finally on a RANSAC plane fit of the
floor, which gives its normal to a fraction of a degree. The yaw about "up" is chosen so that the
dominant walls face the grid's x and z axes (a Manhattan prior), which keeps rooms compact in the
dense grid.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from reconstruct.fusion import SurfaceSamples
from reconstruct.runtime.errors import InputError

log = logging.getLogger(__name__)

#: Refinement cones around the current up estimate, degrees (coarse to fine).
HORIZONTAL_CONES_DEG = (30.0, 15.0, 8.0)
#: The floor is at least this far below the cameras' median height, metres.
FLOOR_BELOW_CAMERAS_M = 0.5
#: The floor plane's RANSAC: inlier distance (m) and the number of random triples.
FLOOR_INLIER_M, FLOOR_RANSAC_ITERATIONS = 0.03, 200
#: Accept the RANSAC floor normal when it is within this angle of the refined up, degrees.
FLOOR_NORMAL_MAX_DEG = 5.0
#: A wall normal is within this angle of horizontal, degrees.
WALL_CONE_DEG = 10.0
#: Below this Manhattan score (0 = directions spread evenly, 1 = all walls at right angles) yaw is left as is.
MIN_MANHATTAN_SCORE = 0.15


@dataclass(frozen=True)
class Alignment:
    """The gravity-aligned frame, and how it was found."""

    world_from_aligned: np.ndarray  #: (4, 4) rigid; aligned frame: y up, floor at y = 0
    up: np.ndarray  #: (3,) unit up direction in the input's world frame
    floor_height: float  #: metres along ``up`` in the world frame
    method: str  #: 'floor-plane', 'horizontal-normals', 'given' or 'cameras'
    floor_found: bool

    @property
    def aligned_from_world(self) -> np.ndarray:
        return np.linalg.inv(self.world_from_aligned)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def camera_up_prior(camera_poses) -> np.ndarray:
    """Mean of the cameras' up vectors (-y of an OpenCV camera) in the world frame."""
    poses = np.asarray(camera_poses)
    up = -poses[:, :3, 1].sum(axis=0)
    if np.linalg.norm(up) < 1e-6 * len(poses):
        raise InputError("cannot estimate gravity: the cameras' up vectors cancel out; pass a gravity vector")
    return _unit(up)


def refine_up(normals: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, bool]:
    """Principal direction of the surface normals near ``up`` (horizontal patches of both signs)."""
    changed = False
    for cone in HORIZONTAL_CONES_DEG:
        near = normals[np.abs(normals @ up) > np.cos(np.radians(cone))]
        if len(near) < 20:
            break
        _, vectors = np.linalg.eigh(near.T @ near)
        candidate = vectors[:, -1]
        up = _unit(candidate if candidate @ up > 0 else -candidate)
        changed = True
    return up, changed


def _fit_floor(surface: SurfaceSamples, up: np.ndarray, camera_height: float):
    """(height, normal or None) of the floor: the lowest well-supported upward-facing layer."""
    heights = surface.points @ up
    facing_up = surface.normals @ up > np.cos(np.radians(15.0))
    candidates = facing_up & (heights < camera_height - FLOOR_BELOW_CAMERAS_M)
    if candidates.sum() < 30:
        return None, None
    h = heights[candidates]
    n_bins = max(1, int(np.ceil((h.max() - h.min()) / 0.05)))  # 5 cm layers
    counts, edges = np.histogram(h, bins=n_bins, range=(h.min(), h.min() + 0.05 * n_bins))
    enough = counts >= max(20, 0.2 * counts.max())
    lowest = int(np.argmax(enough))
    floor = 0.5 * (edges[lowest] + edges[lowest + 1])
    layer = candidates & (np.abs(heights - floor) < 0.1)
    points = surface.points[layer]
    if len(points) < 30:
        return floor, None
    normal, inliers = ransac_plane(points, FLOOR_INLIER_M, FLOOR_RANSAC_ITERATIONS)
    if normal @ up < 0:
        normal = -normal
    return float(np.median(inliers @ normal)), normal


def ransac_plane(points: np.ndarray, threshold: float, iterations: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(unit normal, inlier points) of the plane through the most of ``points`` ((N, 3)) within
    ``threshold``: ``iterations`` random triples, the best one's normal refitted to its inliers
    by least squares.

    Bit for bit the same for the same set of points, in whatever order they come. Open3D's own
    ``segment_plane``, seeded and given the same points in the same order, still returned another
    plane about one call in four: the same scan gave frames a millimetre and a fraction of a
    degree apart, and its grids shifted by a voxel."""
    points = points[np.lexsort(points.T[::-1])]  # a canonical order: everything below depends on the set only
    rng = np.random.default_rng(seed)
    triples = points[rng.integers(0, len(points), size=(iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    length = np.linalg.norm(normals, axis=1)
    good = length > 1e-12
    if not good.any():  # every triple was degenerate (the points lie on a line)
        return np.array([0.0, 1.0, 0.0]), points
    normals = normals[good] / length[good, None]
    offsets = np.einsum("ij,ij->i", normals, triples[good, 0])
    counts = np.concatenate([(np.abs(points @ normals[i:i + 32].T - offsets[i:i + 32]) < threshold).sum(axis=0)
                             for i in range(0, len(normals), 32)])  # 32 planes at a time: bounded memory
    best = int(np.argmax(counts))  # the first of equals: deterministic
    inliers = points[np.abs(points @ normals[best] - offsets[best]) < threshold]
    centre = inliers.mean(axis=0)
    normal = np.linalg.svd(inliers - centre, full_matrices=False)[2][-1]
    normal = normal if normal @ normals[best] > 0 else -normal
    return normal, points[np.abs((points - centre) @ normal) < threshold]


def manhattan_yaw(normals: np.ndarray, x_axis: np.ndarray, z_axis: np.ndarray, up: np.ndarray) -> float | None:
    """Angle about ``up`` (radians) that turns ``x_axis`` onto the dominant wall direction."""
    walls = normals[np.abs(normals @ up) < np.sin(np.radians(WALL_CONE_DEG))]
    if len(walls) < 20:
        return None
    theta = np.arctan2(walls @ z_axis, walls @ x_axis)
    mean = np.exp(4j * theta).mean()  # walls at right angles share 4*theta
    if abs(mean) < MIN_MANHATTAN_SCORE:
        return None
    return float(np.angle(mean) / 4)


def estimate_alignment(surface: SurfaceSamples, camera_poses, gravity=None, align_walls: bool = True) -> Alignment:
    """The gravity-aligned frame for a fused scan.

    Args:
        surface: fused surface points and normals, world frame.
        camera_poses: (N, 4, 4) camera-to-world poses of the fused frames.
        gravity: optional (3,) gravity vector in the world frame (pointing down); if given it is
            trusted as is and only the floor height and yaw are estimated.
        align_walls: rotate about up so the dominant walls face the x and z axes.
    """
    poses = np.asarray(camera_poses, dtype=np.float64)
    if gravity is not None:
        g = np.asarray(gravity, dtype=np.float64).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)) or np.linalg.norm(g) < 1e-9:
            raise InputError(f"gravity must be a non-zero 3-vector, got {gravity}")
        up, method = _unit(-g), "given"
    else:
        up = camera_up_prior(poses)
        up, refined = refine_up(surface.normals, up)
        method = "horizontal-normals" if refined else "cameras"
    camera_height = float(np.median(poses[:, :3, 3] @ up))
    floor, normal = _fit_floor(surface, up, camera_height) if len(surface.points) else (None, None)
    if normal is not None and method != "given" and \
            np.degrees(np.arccos(np.clip(normal @ up, -1, 1))) < FLOOR_NORMAL_MAX_DEG:
        up, method = normal, "floor-plane"
    floor_found = floor is not None
    if not floor_found:
        heights = surface.points @ up if len(surface.points) else poses[:, :3, 3] @ up - 1.5
        floor = float(np.percentile(heights, 0.5))
        log.warning("no floor was seen below the cameras; the lowest surface (%.2f m) stands in for it", floor)
    # A right-handed basis with y = up: x from the world axis least parallel to up.
    seed = np.eye(3)[int(np.argmin(np.abs(up)))]
    x_axis = _unit(seed - (seed @ up) * up)
    z_axis = np.cross(x_axis, up)
    if align_walls and len(surface.normals):
        yaw = manhattan_yaw(surface.normals, x_axis, z_axis, up)
        if yaw is not None:
            x_axis, z_axis = (np.cos(yaw) * x_axis + np.sin(yaw) * z_axis,
                              -np.sin(yaw) * x_axis + np.cos(yaw) * z_axis)
    world_from_aligned = np.eye(4)
    world_from_aligned[:3, :3] = np.stack([x_axis, up, z_axis], axis=1)
    world_from_aligned[:3, 3] = floor * up
    log.info("gravity alignment: up %s (%s), floor at %.3f m", np.round(up, 4), method, floor)
    return Alignment(world_from_aligned, up, float(floor), method, floor_found)
