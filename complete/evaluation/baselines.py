"""The baselines of the paper's Table 1: screened Poisson surface reconstruction of the fused input
(:func:`poisson_tdf`) and 3D-EPN-style block-wise completion without context
(:func:`complete_blockwise`), each as a TDF on the level-0 grid. :mod:`.methods` registers them."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from complete.data.format import TRUNCATION, key
from complete.evaluation.metrics import inside_box
from reconstruct.distance import mesh_tdf
from reconstruct.types import VoxelGrid

#: Poisson: the octree's cube is this many times the samples' bounding cube (Open3D's default).
POISSON_SCALE = 1.1


#: Poisson: the share of the reconstructed vertices with the lowest density (Open3D's estimate of
#: how many samples support a vertex) that is trimmed away, chosen on the val split
#: (``benchmarks/poisson_trim.py``; ``docs/evaluation.md``).
POISSON_TRIM = 0.02


#: Block-wise completion's level-0 block, voxels (x, y, z; y up): the paper's 3D-EPN blocks of
#: 32 x 32 x 64 voxels with the long axis vertical (Dai et al. 2018, appendix), in our axes.
BLOCK_VOXELS = (32, 64, 32)


def poisson_depth(extent_voxels: float, scale: float = POISSON_SCALE) -> int:
    """The octree depth of a Poisson reconstruction whose samples span ``extent_voxels`` voxels
    (their bounding cube's side): the smallest whose finest cell, ``scale * extent / 2^depth``,
    is at most a voxel (so between half a voxel and a voxel)."""
    return max(1, math.ceil(math.log2(max(scale * float(extent_voxels), 1.0))))


def oriented_points(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) float64 vertices used by ``faces`` and (N, 3) unit normals, each the area-weighted
    mean of its faces' normals. The toolkit's meshes wind counter-clockwise seen from free space
    (:class:`viz.mesh.Mesh`), so the normals point into free space, as Poisson reconstruction
    wants them (towards the outside of the indicator function's solid)."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    face_normals = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length: twice the area
    normals = np.zeros_like(v)
    for corner in range(3):
        np.add.at(normals, f[:, corner], face_normals)
    length = np.linalg.norm(normals, axis=1)
    keep = length > 1e-12  # unused vertices, and those whose faces cancel out
    return v[keep], normals[keep] / length[keep, None]


@dataclass(frozen=True, eq=False)
class PoissonSurface:
    """A screened Poisson reconstruction (:func:`poisson_reconstruct`), or what its density trim
    and clip kept of one (:meth:`trimmed`)."""

    vertices: np.ndarray  #: (V, 3) float64, the samples' units and frame
    faces: np.ndarray  #: (T, 3) int64
    densities: np.ndarray  #: (V,) float64 Open3D's density per vertex: low where few samples support it
    depth: int  #: octree depth
    vertices_untrimmed: int  #: vertices Poisson made, before any trim or clip

    def trimmed(self, trim: float = POISSON_TRIM, bounds: np.ndarray | None = None) -> "PoissonSurface":
        """The **density trim**: without the vertices whose density is below its ``trim`` quantile,
        nor those outside ``bounds`` ((2, 3) min and max corner; None: no clip), nor their faces.
        Poisson closes the surface everywhere; its surface far from any sample, where the octree
        stayed shallow, is the low-density part: spurious sheets, but also the lids over holes."""
        if not 0 <= trim < 1:
            raise ValueError(f"the density trim is a quantile in [0, 1), got {trim}")
        keep = np.ones(len(self.vertices), bool)
        if trim > 0 and len(self.densities):
            keep &= self.densities >= np.quantile(self.densities, trim)
        if bounds is not None:
            keep &= inside_box(self.vertices, bounds)
        faces = self.faces[keep[self.faces].all(axis=1)]
        used = np.zeros(len(self.vertices), bool)
        used[faces] = True
        remap = np.cumsum(used) - 1
        return PoissonSurface(self.vertices[used], remap[faces], self.densities[used], self.depth,
                              self.vertices_untrimmed)


def poisson_reconstruct(points: np.ndarray, normals: np.ndarray, depth: int, scale: float = POISSON_SCALE,
                        threads: int = -1) -> PoissonSurface:
    """Open3D's screened Poisson surface reconstruction (Kazhdan and Hoppe 2013) of (N, 3) ``points``
    with (N, 3) outward ``normals`` at octree ``depth``, untrimmed; Open3D's defaults otherwise
    (point weight 2, 1.5 samples per node). ``threads`` -1: Open3D's default (OpenMP's)."""
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    cloud.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    mesh, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        cloud, depth=int(depth), scale=float(scale), n_threads=int(threads))
    vertices = np.asarray(mesh.vertices)
    return PoissonSurface(vertices, np.asarray(mesh.triangles, np.int64), np.asarray(densities), int(depth),
                          len(vertices))


def poisson_tdf(grid: VoxelGrid, mesh_config=None, trim: float = POISSON_TRIM,
                threads: int = -1) -> tuple[np.ndarray, dict]:
    """The Poisson baseline's (X, Y, Z) float32 TDF of a scan's level-0 ``grid``, and what
    prediction.json records of it: the octree depth, the oriented points, and Poisson's vertices
    before and after the trim and the clip.

    The level-0 input's fused surface (:func:`viz.mesh.extract_mesh` with ``mesh_config``, None:
    the pipeline's default), in voxel coordinates, its vertices with area-weighted normals pointing
    into free space (:func:`oriented_points`); Open3D's screened Poisson reconstruction of them
    (:func:`poisson_reconstruct`) at the smallest octree depth whose finest cell is at most a voxel
    (:func:`poisson_depth`), with Open3D's defaults otherwise (scale 1.1, point weight 2, 1.5
    samples per node); the **density trim** of the ``trim`` lowest-density vertices (default
    :data:`POISSON_TRIM`, chosen on the val split: ``docs/evaluation.md``) and a clip to the
    grid's bounds (:meth:`PoissonSurface.trimmed`); then the exact distance from each voxel centre
    to that surface in voxels, truncated at 3 (:func:`mesh_tdf`). A scan with no fused surface
    gives 3 everywhere."""
    from viz.mesh import MeshConfig, extract_mesh

    fused = extract_mesh(grid, MeshConfig() if mesh_config is None else mesh_config)
    points, normals = oriented_points(grid.world_to_voxel(fused.vertices), fused.faces)
    info = {"points": len(points), "trim": trim}
    if len(points) == 0:
        return np.full(grid.shape, TRUNCATION, np.float32), info
    depth = poisson_depth(float(np.ptp(points, axis=0).max()))
    bounds = np.stack([np.full(3, -0.5), np.array(grid.shape) - 0.5])  # the voxels' extent
    surface = poisson_reconstruct(points, normals, depth, threads=threads).trimmed(trim, bounds)
    info.update(depth=depth, poisson_vertices=surface.vertices_untrimmed, vertices=len(surface.vertices))
    return mesh_tdf(surface.vertices, surface.faces, grid.shape, threads=max(threads, 0)), info


def block_starts(shape, block=BLOCK_VOXELS):
    """Level-0 start voxel of each block that tiles a grid of ``shape`` (the last ones overhang)."""
    return [tuple(int(s) for s in start) for start in
            np.stack(np.meshgrid(*(range(0, n, b) for n, b in zip(shape, block)), indexing="ij"), -1).reshape(-1, 3)]


def complete_blockwise(model, arrays: dict, block=BLOCK_VOXELS) -> tuple[np.ndarray, np.ndarray, dict]:
    """The 3D-EPN-style block-wise completion of a shard: ``model`` (a :class:`complete.network.hierarchy.ScanComplete`
    from level 0, every level) run on each block of ``block`` level-0 voxels alone, with no
    surrounding context (Dai et al. 2018, appendix): level ``l`` reads the block's
    ``block / 2^l`` sub-volume of the shard's level-``l`` input, unknown where the block overhangs
    the scene, and the level-0 outputs are tiled back. Returns the (X, Y, Z) TDF (float32) and labels
    (uint8) of the level-0 grid and ``{"blocks", "block_voxels", "level_seconds"}``."""
    from complete.data.format import encode_levels

    factor = 2 ** model.levels  # each level's block must split into whole cells of 2x2x2 voxels
    if any(b % factor for b in block):
        raise ValueError(f"a block of {tuple(block)} voxels does not halve into whole cells at each of "
                         f"{model.levels} levels; each side must be a multiple of {factor}")
    shape = arrays[key(0, "known")].shape
    tdf = np.empty(shape, np.float32)
    labels = np.empty(shape, np.uint8)
    seconds = [0.0] * model.levels
    starts = block_starts(shape, block)
    for start in starts:
        results = model.complete_levels(encode_levels(arrays, range(model.levels), crop=(start, block)))
        inside = tuple(slice(a, min(a + b, n)) for a, b, n in zip(start, block, shape))
        local = tuple(slice(0, r.stop - r.start) for r in inside)
        tdf[inside] = results[0].tdf[local]
        labels[inside] = results[0].labels[local]
        for lv, r in enumerate(results):
            seconds[lv] += r.seconds
    return tdf, labels, {"blocks": len(starts), "block_voxels": list(block),
                         "level_seconds": [round(s, 3) for s in seconds]}
