"""What a complete scan of a procedural scene would hold: the surfaces visible from its free space.

The paper's target is the TDF of the whole scene mesh. A scanner inside the rooms never sees the
underside of a floor slab, the outer faces of the apartment's walls or the faces of furniture
pressed against a wall, so a network trained on that target learns to put surface there: a
second floor under the real one, and the backs of walls. This module makes the target of a
*complete scan* instead:

* **visible triangles** (:func:`visible_triangles`): those that a ray from some point of the rooms'
  free space hits first, front face on. The points are a grid over the floor plan at a few heights
  (:class:`VisibilityConfig`), inside the rooms, clear of every surface and outside every solid;
  each casts rays uniformly over the sphere;
* **targets** (:func:`complete.synth.pairs.complete_scan_targets`): per level, the TDF of the
  visible triangles alone (:func:`visible_surface`; voxels, truncated at 3), the class of the
  nearest visible triangle, and a **known** mask (:func:`complete_scan_known`): the voxels a
  complete scan would observe, the rooms' free space and the band of the truncation around the
  visible surface. Voxels deep inside walls, slabs and furniture, and those outside the apartment,
  are unknown: a loss should train them neither as surface nor as empty.

Every primitive of a scene is closed and outward-facing (:mod:`.geometry`), so a ray that starts in
free space hits a front face first, and one that starts inside a solid hits a back face first:
that is the test of :func:`inside_solid`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.distance import MeshDistance
from reconstruct.types import TRUNCATION_VOXELS

#: Directions of the rays that decide whether a point is inside a solid: the 6 axes and the 8
#: diagonals. The point is inside when most of them first hit a back face. A ray that leaves a
#: solid where another face lies on its face (a wall standing on the floor slab, a cabinet against
#: a wall) may hit either face, so one ray cannot decide; most of 14 do.
SOLID_PROBES = (np.concatenate([np.eye(3), -np.eye(3), np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T
                                / np.sqrt(3)]).astype(np.float32))


@dataclass(frozen=True)
class VisibilityConfig:
    """Where the viewpoints of a complete scan are, and how many rays each casts."""

    spacing: float = 0.4
    """Viewpoint grid over the floor plan, metres."""
    heights: tuple[float, ...] = (0.25, 0.9, 1.6, 2.2)
    """Viewpoint heights over the floor, metres (those above the ceiling less ``clearance`` are dropped)."""
    clearance: float = 0.1
    """A viewpoint is at least this far from every surface, metres."""
    rays: int = 2048
    """Rays per viewpoint, spread uniformly over the sphere."""


def sphere_directions(n: int) -> np.ndarray:
    """(n, 3) float32 unit vectors spread uniformly over the sphere (a Fibonacci lattice)."""
    i = np.arange(n, dtype=np.float64) + 0.5
    y = 1 - 2 * i / n
    r = np.sqrt(np.maximum(0.0, 1 - y * y))
    phi = np.pi * (3 - np.sqrt(5)) * i
    return np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=1).astype(np.float32)


def first_hits(raycaster, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first triangle hit by each ray (-1 for none) and whether it was hit on its front face,
    for (N, 3) ``origins`` and unit ``directions`` (:class:`reconstruct.synthetic.SceneRaycaster`)."""
    import open3d.core as o3c

    rays = np.concatenate([origins, directions], axis=1).astype(np.float32)
    hit = raycaster.scene.cast_rays(o3c.Tensor.from_numpy(np.ascontiguousarray(rays)), nthreads=raycaster.threads)
    t = hit["t_hit"].numpy()
    ids = np.where(np.isfinite(t), hit["primitive_ids"].numpy().astype(np.int64), -1)
    front = np.einsum("ij,ij->i", hit["primitive_normals"].numpy(), directions) < 0
    return ids, front & (ids >= 0)


def inside_solid(raycaster, points: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
    """(N,) bool: the points that lie inside a closed primitive (a wall, a slab, a piece of
    furniture): most of the :data:`SOLID_PROBES` rays from them first hit a back face."""
    points = np.asarray(points, np.float32)
    out = np.zeros(len(points), bool)
    k = len(SOLID_PROBES)
    for start in range(0, len(points), chunk):
        p = points[start:start + chunk]
        ids, front = first_hits(raycaster, np.repeat(p, k, axis=0), np.tile(SOLID_PROBES, (len(p), 1)))
        back = ((ids >= 0) & ~front).reshape(len(p), k)
        out[start:start + chunk] = back.sum(axis=1) * 2 > k
    return out


def free_space_viewpoints(scene, raycaster, config: VisibilityConfig | None = None) -> np.ndarray:
    """(N, 3) float32 viewpoints of a complete scan: a grid over the floor plan at the configured
    heights, inside some room, at least ``clearance`` from every surface and outside every solid."""
    config = config or VisibilityConfig()
    lo, hi = scene.bounds[0][[0, 2]], scene.bounds[1][[0, 2]]
    xs = np.arange(lo[0] + config.spacing / 2, hi[0], config.spacing)
    zs = np.arange(lo[1] + config.spacing / 2, hi[1], config.spacing)
    xz = np.stack(np.meshgrid(xs, zs, indexing="ij"), -1).reshape(-1, 2)
    xz = xz[scene.inside_room(xz, margin=config.clearance)]
    heights = [h for h in config.heights if config.clearance <= h <= scene.ceiling_height - config.clearance]
    points = np.concatenate([np.column_stack([xz[:, 0], np.full(len(xz), h), xz[:, 1]]) for h in heights]
                            ) if heights and len(xz) else np.zeros((0, 3))
    points = points.astype(np.float32)
    if len(points) == 0:
        return points
    clear = raycaster.nearest_surface(points)[0] >= config.clearance
    points = points[clear]
    return points[~inside_solid(raycaster, points)]


def visible_triangles(scene, raycaster, viewpoints: np.ndarray, rays: int = 2048,
                      chunk: int = 1 << 21) -> np.ndarray:
    """(T,) bool: the scene's triangles that some ray from ``viewpoints`` hits first, on the front."""
    visible = np.zeros(len(scene.triangles), bool)
    directions = sphere_directions(rays)
    per_chunk = max(1, chunk // rays)
    for start in range(0, len(viewpoints), per_chunk):
        origins = np.repeat(np.asarray(viewpoints[start:start + per_chunk], np.float32), rays, axis=0)
        ids, front = first_hits(raycaster, origins, np.tile(directions, (len(origins) // rays, 1)))
        visible[ids[front]] = True
    return visible


def visible_surface(scene, visible: np.ndarray, threads: int = 0):
    """The closest-point query of the ``visible`` triangles alone: (N, 3) points -> (N,) distance
    and (N,) index of the nearest visible triangle in the scene's triangles (-1 and infinity when
    none is visible), for :func:`complete.synth.pairs.compute_targets`."""
    ids = np.flatnonzero(visible)
    if len(ids) == 0:
        return lambda points: (np.full(len(points), np.inf, np.float32), np.full(len(points), -1, np.int64))
    distance_to = MeshDistance(scene.vertices, scene.triangles[ids], threads=threads)

    def nearest(points):
        d, tri = distance_to(points)
        return d, ids[tri]

    return nearest


def complete_scan_known(scene, grid, raycaster, tdf: np.ndarray) -> np.ndarray:
    """The voxels a complete scan observes, on ``grid`` with the visible surface's ``tdf``: within
    the truncation of the visible surface, or in the rooms' free space (inside a room's footprint, between the floor and the ceiling, outside
    every solid)."""
    known = tdf < TRUNCATION_VOXELS
    ijk = np.argwhere(~known)
    centres = grid.voxel_to_world(ijk)
    candidate = (scene.inside_room(centres[:, [0, 2]]) & (centres[:, 1] >= 0)
                 & (centres[:, 1] <= scene.ceiling_height))
    free = np.zeros(len(ijk), bool)
    free[candidate] = ~inside_solid(raycaster, centres[candidate].astype(np.float32))
    known[tuple(ijk[free].T)] = True
    return known
