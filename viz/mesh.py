"""Marching cubes (scikit-image) on dense grids into coloured triangle meshes."""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from reconstruct.types import VoxelGrid
from semantics.labels import CLASSES, NUM_CLASSES

log = logging.getLogger(__name__)


@dataclass
class MeshConfig:
    """How a fused grid becomes a display mesh."""

    min_weight: float = 3.0
    """Only voxels fused from at least this many frames carry surface (Open3D's default, 3)."""
    min_component_faces: int = 200
    """Connected pieces with fewer faces are dropped as sensor noise (0 keeps everything)."""


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh in metres, in the input's world frame."""

    vertices: np.ndarray  #: (N, 3) float32 metres
    faces: np.ndarray  #: (M, 3) int32 vertex indices, counter-clockwise seen from outside (free space)
    colors: np.ndarray | None = None  #: (N, 3) uint8 RGB per vertex
    labels: np.ndarray | None = None  #: (N,) uint8 semantic class per vertex (semantics.CLASSES)

    def __post_init__(self):
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"vertices must be (N, 3), got {self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise ValueError(f"faces must be (M, 3), got {self.faces.shape}")
        n = len(self.vertices)
        if self.colors is not None and self.colors.shape != (n, 3):
            raise ValueError(f"colors must be ({n}, 3), got {self.colors.shape}")
        if self.labels is not None and self.labels.shape != (n,):
            raise ValueError(f"labels must be ({n},), got {self.labels.shape}")
        if self.labels is not None and n and int(self.labels.max()) >= NUM_CLASSES:
            raise ValueError(f"labels must be class ids below {NUM_CLASSES}, got {int(self.labels.max())}")

    def transformed(self, transform: np.ndarray) -> "Mesh":
        """The mesh moved by a 4x4 rigid transform."""
        m = np.asarray(transform, dtype=np.float64)
        vertices = (self.vertices @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
        return Mesh(vertices, self.faces, self.colors, self.labels)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner, metres."""
        if len(self.vertices) == 0:
            return np.zeros((2, 3))
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])


def mesh_stats(mesh: Mesh) -> dict:
    """The numbers that accompany a mesh: counts, bounding box (metres, in the mesh's frame) and,
    for a labelled mesh, vertices per class (every class, zeros included)."""
    lo, hi = mesh.bounds
    stats = {
        "vertices": int(len(mesh.vertices)),
        "faces": int(len(mesh.faces)),
        "bounds_min": [round(float(v), 4) for v in lo],
        "bounds_max": [round(float(v), 4) for v in hi],
        "extent": [round(float(v), 4) for v in hi - lo],
    }
    if mesh.labels is not None:
        counts = np.bincount(mesh.labels, minlength=NUM_CLASSES)
        stats["label_histogram"] = {name: int(counts[i]) for i, name in enumerate(CLASSES)}
    return stats


def describe_mesh(stats: dict) -> str:
    """One line for a CLI summary from :func:`mesh_stats`."""
    extent = " x ".join(f"{v:.2f}" for v in stats["extent"])
    line = f"{stats['vertices']} vertices, {stats['faces']} faces, box {extent} m"
    histogram = stats.get("label_histogram")
    if histogram:
        total = max(1, sum(histogram.values()))
        top = sorted(((n, name) for name, n in histogram.items() if n), reverse=True)
        line += "; labels " + ", ".join(f"{name} {100 * n / total:.0f}%" for n, name in top)
    return line


def extract_mesh(grid: VoxelGrid, config: MeshConfig | None = None, observed: np.ndarray | None = None) -> Mesh:
    """The zero level set of ``grid.tsdf`` as a mesh, in the world frame.

    Triangles are made only in cells whose eight corner voxels were all ``observed`` (default:
    voxels with fusion weight of at least ``config.min_weight``, or ``known`` voxels when the grid
    has no weights), so no surface appears at the border between observed and unobserved space.
    Vertex colours come from ``grid.color``.
    """
    config = config or MeshConfig()
    if observed is None:
        observed = grid.weight >= config.min_weight if grid.weight is not None else grid.known
    # Unobserved voxels read "free"; cells with an unobserved corner are skipped altogether (the
    # mask), so no surface appears at the border between observed and unobserved space.
    volume = np.where(observed, grid.tsdf, np.float32(3.0))
    vertices, faces = _marching_cubes_observed(volume, observed)
    if config.min_component_faces > 0:
        faces = drop_small_components(faces, len(vertices), config.min_component_faces)
    used = np.zeros(len(vertices), bool)
    used[faces] = True
    remap = np.cumsum(used) - 1
    vertices, faces = vertices[used], remap[faces].astype(np.int32)
    colors = None
    if grid.color is not None:
        nearest = np.clip(np.rint(vertices).astype(np.int64), 0, np.array(volume.shape) - 1)
        colors = grid.color[nearest[:, 0], nearest[:, 1], nearest[:, 2]]
    points = grid.voxel_to_world(vertices)
    # skimage winds faces counter-clockwise seen from the side where the field grows: free space.
    return Mesh(points.astype(np.float32), faces.astype(np.int32), colors)


def observed_cells(observed: np.ndarray) -> np.ndarray:
    """The mask that makes scikit-image's ``marching_cubes`` visit only the cells whose eight
    corners are all observed.

    scikit-image visits the cell with lower corner (i, j, k) when ``mask[i + 1, j + 1, k + 1]``
    holds (checked in tests/viz/test_mesh.py), so the mask is ``observed`` eroded towards
    higher indices.
    """
    cells = observed.copy()
    for axis in range(3):
        lower = [slice(None)] * 3
        upper = [slice(None)] * 3
        lower[axis], upper[axis] = slice(None, -1), slice(1, None)
        cells[tuple(upper)] &= cells[tuple(lower)]  # numpy buffers overlapping in-place operands
        first = [slice(None)] * 3
        first[axis] = 0
        cells[tuple(first)] = False  # no cell has its upper corner on the first layer
    return cells


def _marching_cubes_observed(volume: np.ndarray, observed: np.ndarray):
    """Vertices (N, 3) in voxel coordinates and faces (M, 3) of the zero crossings in the cells
    whose corners are all observed; faces whose corners coincide are dropped."""
    from skimage.measure import marching_cubes

    empty = np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64)
    if min(volume.shape) < 2 or not (volume < 0).any() or volume.max() < 0:
        return empty  # no zero crossing anywhere
    try:
        # allow_degenerate=True skips scikit-image's vertex merging pass; the few zero-area faces
        # (where the surface passes exactly through a voxel centre) are dropped below.
        vertices, faces, _, _ = marching_cubes(volume, level=0.0, allow_degenerate=True,
                                               mask=observed_cells(observed))
    except RuntimeError:  # no crossing in any observed cell
        return empty
    corners = vertices[faces]
    flat = (np.all(corners[:, 0] == corners[:, 1], axis=1) | np.all(corners[:, 1] == corners[:, 2], axis=1)
            | np.all(corners[:, 0] == corners[:, 2], axis=1))
    return vertices, faces[~flat]


def drop_small_components(faces: np.ndarray, n_vertices: int, min_faces: int) -> np.ndarray:
    """The faces of the edge-connected pieces that have at least ``min_faces`` faces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(faces) == 0:
        return faces
    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_vertices, n_vertices))
    _, piece = connected_components(graph, directed=False)
    sizes = np.bincount(piece[faces[:, 0]])
    return faces[sizes[piece[faces[:, 0]]] >= min_faces]


def extract_completion_mesh(result) -> Mesh:
    """The completed surface (``result.tdf`` at ``result.iso_level``) with per-vertex labels.

    Vertex colours come from the fused colour where the input grid has them.
    """
    from skimage.measure import marching_cubes

    tdf, grid = result.tdf, result.grid
    if tdf.min() > result.iso_level or tdf.max() < result.iso_level:
        return Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32))
    vertices, faces, _, _ = marching_cubes(tdf, level=result.iso_level, allow_degenerate=False)
    nearest = np.clip(np.rint(vertices).astype(np.int64), 0, np.array(tdf.shape) - 1)
    labels = result.labels[nearest[:, 0], nearest[:, 1], nearest[:, 2]].astype(np.uint8)
    colors = None
    if grid.color is not None:
        colors = grid.color[nearest[:, 0], nearest[:, 1], nearest[:, 2]]
    # The TDF grows away from the surface, so faces wind counter-clockwise seen from outside it.
    return Mesh(grid.voxel_to_world(vertices).astype(np.float32), faces.astype(np.int32), colors, labels)
