"""Exact distances from points to a triangle mesh: closest-point queries of Open3D's RaycastingScene.

Evaluation measures meshes with them (accuracy, completeness, F-score); the baselines and the
self-supervised pairs' targets read a mesh as a TDF through them (:func:`mesh_tdf`), and the
procedural training targets are the distances to the scanned scene
(:meth:`reconstruct.synthetic.SceneRaycaster.nearest_surface`).
"""
from __future__ import annotations

import math

import numpy as np

from reconstruct.types import TRUNCATION_VOXELS


def raycasting_scene(vertices: np.ndarray, faces: np.ndarray):
    """An Open3D ``RaycastingScene`` of one triangle mesh: (V, 3) ``vertices`` (stored as float32)
    and (T, 3) ``faces``."""
    import open3d as o3d
    import open3d.core as o3c

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3c.Tensor(np.asarray(vertices).astype(np.float32)),
                        o3c.Tensor(np.asarray(faces).astype(np.uint32)))
    return scene


def closest_points(scene, points: np.ndarray, threads: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(N,) unsigned distance (the points' units) and (N,) int64 index of the nearest triangle of
    (N, 3) ``points`` in the RaycastingScene ``scene``. ``threads`` = 0 uses every core."""
    import open3d.core as o3c

    result = scene.compute_closest_points(o3c.Tensor(np.ascontiguousarray(points, np.float32)), nthreads=threads)
    distance = np.linalg.norm(result["points"].numpy() - points, axis=1)
    return distance, result["primitive_ids"].numpy().astype(np.int64)


class MeshDistance:
    """Closest-point queries against one triangle mesh, (V, 3) ``vertices`` and (T, 3) ``faces``,
    built once for many queries."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, threads: int = 0):
        self.scene = raycasting_scene(vertices, faces)
        self.threads = threads

    def __call__(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) distance and (N,) nearest triangle of (N, 3) ``points`` (:func:`closest_points`)."""
        return closest_points(self.scene, points, self.threads)


def surface_distance(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, threads: int = 0) -> np.ndarray:
    """(N,) exact distance from (N, 3) ``points`` (as float32) to the triangle mesh (V, 3) / (T, 3)."""
    return MeshDistance(vertices, faces, threads)(np.asarray(points, np.float32))[0]


def mesh_tdf(vertices: np.ndarray, faces: np.ndarray, shape, truncation: float = TRUNCATION_VOXELS,
             chunk: int = 1 << 20, threads: int = 0) -> np.ndarray:
    """(X, Y, Z) float32 TDF of a mesh given in **voxel coordinates** (voxel centres at integers):
    the exact distance from each voxel centre to the nearest triangle (:class:`MeshDistance`'s
    closest-point queries), truncated at ``truncation``.

    Only voxels that can be nearer than ``truncation`` are queried: those within ``truncation``
    plus the mesh's longest edge (a bound on how far a point of a triangle lies from its nearest
    vertex) plus half a voxel, in each axis, of a vertex's voxel (its nearest voxel in the grid,
    for vertices outside it); the rest are ``truncation``. Tested against querying every voxel."""
    from scipy.ndimage import maximum_filter

    shape = tuple(int(s) for s in shape)
    tdf = np.full(shape, np.float32(truncation))
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if len(f) == 0:
        return tdf
    edges = np.concatenate([v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 1]], v[f[:, 0]] - v[f[:, 2]]])
    reach = math.ceil(truncation + float(np.linalg.norm(edges, axis=1).max()) + 0.5)
    # clipping a vertex to the grid moves it no farther from any voxel, in each axis
    seeds = np.zeros(shape, np.uint8)
    ijk = np.rint(np.clip(v[np.unique(f)], 0, np.array(shape) - 1)).astype(np.int64)
    seeds[tuple(ijk.T)] = 1
    band = maximum_filter(seeds, size=2 * reach + 1, mode="constant").astype(bool)
    distance = MeshDistance(v, f, threads=threads)
    queries = np.argwhere(band)
    out = np.empty(len(queries), np.float32)
    for start in range(0, len(queries), chunk):
        part = queries[start:start + chunk].astype(np.float32)
        out[start:start + chunk] = distance(part)[0]
    tdf[tuple(queries.T)] = np.minimum(out, truncation)
    return tdf
