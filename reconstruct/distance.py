"""Exact distances from points to a triangle mesh: closest-point queries of Open3D's RaycastingScene.

Evaluation measures meshes with them (accuracy, completeness, F-score), the baselines read a mesh
as a TDF through them, and the training targets are the distances to the scanned scene
(:meth:`reconstruct.synthetic.SceneRaycaster.nearest_surface`).
"""
from __future__ import annotations

import numpy as np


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
