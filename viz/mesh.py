"""Marching cubes (scikit-image) on dense grids into coloured triangle meshes."""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from reconstruct.runtime.errors import InputError
from reconstruct.types import TRUNCATION_VOXELS, BlockGrid, VoxelGrid
from semantics.labels import CLASSES, NUM_CLASSES

log = logging.getLogger(__name__)


#: Vertex colours of a labelled mesh (:attr:`MeshConfig.color`).
MESH_COLORS = ("rgb", "semantic")


@dataclass(frozen=True)
class MeshConfig:
    """How a fused grid, or a completion of it, becomes a display mesh. What only a completion's
    mesh needs (which surface, restraint, holes) is :class:`complete.config.CompletionConfig`'s."""

    min_weight: float = 3.0
    """Only voxels fused from at least this many frames carry surface (Open3D's default, 3)."""
    min_component_faces: int = 200
    """Connected pieces with fewer faces are dropped as sensor noise (0 keeps everything)."""
    color: str = "rgb"
    """Vertex colours of a completed mesh: 'rgb' (the fused colour, carried from the nearest fused
    voxel into completed regions) or 'semantic' (``semantics.PALETTE`` by vertex label). A fused
    mesh, which has no labels, is always coloured 'rgb'."""

    def __post_init__(self):
        if self.color not in MESH_COLORS:
            raise InputError(f"mesh color must be one of {', '.join(MESH_COLORS)}, got {self.color!r}")


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh in metres, in the input's world frame."""

    vertices: np.ndarray  #: (N, 3) float32 metres
    faces: np.ndarray  #: (M, 3) int32 vertex indices, counter-clockwise seen from outside (free space)
    colors: np.ndarray | None = None  #: (N, 3) uint8 RGB per vertex
    labels: np.ndarray | None = None  #: (N,) uint8 semantic class per vertex (semantics.CLASSES)
    #: (N,) bool per vertex of a completed mesh: True where the input saw the surface, False where it
    #: was completed (:func:`complete.meshing.extract_completion_mesh`); None for meshes that are all input
    observed: np.ndarray | None = None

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
        if self.observed is not None and (self.observed.shape != (n,) or self.observed.dtype != bool):
            raise ValueError(f"observed must be ({n},) bool, got {self.observed.dtype} {self.observed.shape}")

    @classmethod
    def empty(cls) -> "Mesh":
        """A mesh with no vertices and no faces."""
        return cls(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32))

    def transformed(self, transform: np.ndarray) -> "Mesh":
        """The mesh moved by a 4x4 rigid transform."""
        m = np.asarray(transform, dtype=np.float64)
        vertices = (self.vertices @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
        return Mesh(vertices, self.faces, self.colors, self.labels, self.observed)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner, metres."""
        if len(self.vertices) == 0:
            return np.zeros((2, 3))
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])


def face_areas(mesh: Mesh) -> np.ndarray:
    """(M,) float64 area of each face, square metres."""
    v = mesh.vertices.astype(np.float64)[mesh.faces]
    return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)


def face_labels(labels: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(M,) uint8 one class per face: the majority of its corners' labels (the first corner's when
    all three differ), so no face is split between two classes."""
    l0, l1, l2 = (labels[faces[:, i]] for i in range(3))
    return np.where((l1 == l2) & (l0 != l1), l1, l0)


def mesh_stats(mesh: Mesh) -> dict:
    """The numbers that accompany a mesh: counts, bounding box (metres, in the mesh's frame), surface
    area (m^2) and:

    * for a labelled mesh, ``label_histogram`` (vertices per class) and ``label_area_m2`` (the
      area of the faces of each class, a face's class being its corners' majority label, as
      rendered); every class, zeros included;
    * for a completed mesh (one with ``observed``), ``completed_area_m2``: the faces whose three
      vertices were all completed (``observed`` False), and ``observed_area_m2``: all the others,
      so that the two add up to ``area_m2``.
    """
    lo, hi = mesh.bounds
    area = face_areas(mesh)
    stats = {
        "vertices": int(len(mesh.vertices)),
        "faces": int(len(mesh.faces)),
        "bounds_min": [round(float(v), 4) for v in lo],
        "bounds_max": [round(float(v), 4) for v in hi],
        "extent": [round(float(v), 4) for v in hi - lo],
        "area_m2": round(float(area.sum()), 4),
    }
    if mesh.observed is not None:
        completed = float(area[~mesh.observed[mesh.faces].any(axis=1)].sum())
        stats["completed_area_m2"] = round(completed, 4)
        stats["observed_area_m2"] = round(float(area.sum()) - completed, 4)
    if mesh.labels is not None:
        counts = np.bincount(mesh.labels, minlength=NUM_CLASSES)
        stats["label_histogram"] = {name: int(counts[i]) for i, name in enumerate(CLASSES)}
        per_class = np.bincount(face_labels(mesh.labels, mesh.faces), weights=area, minlength=NUM_CLASSES)
        stats["label_area_m2"] = {name: round(float(per_class[i]), 4) for i, name in enumerate(CLASSES)}
    return stats


def describe_mesh(stats: dict) -> str:
    """One line for a CLI summary from :func:`mesh_stats`."""
    extent = " x ".join(f"{v:.2f}" for v in stats["extent"])
    line = f"{stats['vertices']} vertices, {stats['faces']} faces, box {extent} m"
    if "completed_area_m2" in stats:
        share = stats["completed_area_m2"] / max(stats["area_m2"], 1e-12)
        line += f", {stats['area_m2']:.1f} m^2 of surface ({100 * share:.0f}% completed)"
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
    vertices, faces = zero_crossing(grid.tsdf, observed)
    colors = None
    if grid.color is not None:
        colors = grid.color[nearest_voxel(vertices, grid.tsdf.shape)]
    return finish_mesh(vertices, faces, colors, grid.voxel_to_world, config)


def zero_crossing(tsdf: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The zero level set of ``tsdf`` in the cells whose eight corners are all ``observed``:
    (N, 3) float32 vertices in voxel coordinates (voxel centres at integers) and (M, 3) faces,
    as :func:`extract_mesh` finds them before it moves them to the world frame."""
    # Unobserved voxels read "free"; cells with an unobserved corner are skipped altogether (the
    # mask), so no surface appears at the border between observed and unobserved space.
    volume = np.where(observed, tsdf, np.float32(TRUNCATION_VOXELS))
    return _marching_cubes_cells(volume, observed_cells(observed))


def nearest_voxel(vertices: np.ndarray, shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (i, j, k) index arrays of the voxel nearest each of (N, 3) voxel-coordinate vertices,
    inside a grid of ``shape``: index a grid's per-voxel arrays with it."""
    nearest = np.clip(np.rint(vertices).astype(np.int64), 0, np.array(shape[:3]) - 1)
    return nearest[:, 0], nearest[:, 1], nearest[:, 2]


def extract_block_mesh(blocks: BlockGrid, config: MeshConfig | None = None) -> Mesh:
    """The zero level set of a sparse :class:`BlockGrid` as a mesh, in the world frame: the surface
    :func:`extract_mesh` finds in a dense grid that covers every block (tested), at the cost of the
    blocks rather than of their bounding box.

    Each block is padded to ``(b+1)^3`` voxels with the first layers of its +x, +y and +z neighbours,
    so that every cell whose corners are fused lies in one padded block. The padded blocks are laid
    side by side in a cube for a single scikit-image call (a cube, not a row, keeps the float32
    vertex coordinates small and precise); cells across the seams between them are masked out, and
    the vertices that two neighbouring blocks both find are welded (:func:`weld_block_faces`).
    """
    config = config or MeshConfig()
    b = blocks.block_resolution
    if len(blocks) == 0:
        return Mesh.empty()
    index = BlockIndex(blocks.keys)
    neighbours = np.stack([index.rows(blocks.keys + np.array(o)) for o in PAD_OFFSETS], axis=1)
    observed = blocks.weight >= config.min_weight
    # Only blocks whose padded form holds observed voxels on both sides of the surface can hold
    # any of it: a bound from each block's own voxels and its padding neighbours'.
    below = np.any(observed & (blocks.tsdf < 0), axis=(1, 2, 3))
    above = np.any(observed & (blocks.tsdf >= 0), axis=(1, 2, 3))

    def or_neighbours(flag):
        return flag | np.append(flag, False)[neighbours].any(axis=1)  # row -1 reads False

    crossing = np.nonzero(or_neighbours(below) & or_neighbours(above) & (below | above))[0]
    n = len(crossing)
    if n == 0:
        return Mesh.empty()
    a = int(np.ceil(n ** (1 / 3)))
    layout = np.array([a, a, -(-n // (a * a))])  # blocks along x, y and z of the cube
    tsdf, observed = pad_blocks([blocks.tsdf, observed], [np.float32(TRUNCATION_VOXELS), False], neighbours, crossing,
                                rows=int(layout.prod()))
    tsdf[~observed] = TRUNCATION_VOXELS  # unobserved voxels read "free", as in extract_mesh
    keys = blocks.keys[crossing]
    cells = observed_cells(observed, axes=(1, 2, 3))  # a block's first layers are False: the seams
    side = b + 1

    def cube(tiles):
        return tiles.reshape(*layout, side, side, side).transpose(0, 3, 1, 4, 2, 5).reshape(layout * side)

    vertices, faces = _marching_cubes_cells(cube(tsdf), cube(cells))
    tile = vertices.astype(np.int64) // side  # coordinates are >= 0: truncation floors them
    local = vertices - tile * side
    row = (tile[:, 0] * layout[1] + tile[:, 1]) * layout[2] + tile[:, 2]
    lattice = keys[row] * b + local
    colors = None
    if blocks.color is not None:  # the nearest voxel's, in this block or a padding neighbour
        nearest = np.rint(lattice).astype(np.int64) - keys[row] * b  # 0 .. b on each axis
        over = nearest == b
        column = NEIGHBOUR_COLUMN[over[:, 0] * 4 + over[:, 1] * 2 + over[:, 2]]
        owner = np.where(column < 0, crossing[row], neighbours[crossing[row], column])
        i, j, k = (nearest - over * b).T
        colors = np.where((owner >= 0)[:, None], blocks.color[owner, i, j, k], np.uint8(0))
    faces = weld_block_faces(lattice, local, b)[faces]
    return finish_mesh(lattice, faces, colors, blocks.voxel_to_world, config)


def weld_block_faces(lattice: np.ndarray, local: np.ndarray, b: int) -> np.ndarray:
    """For each vertex, the index of the vertex it is welded to (itself if none).

    A vertex on a block's face (a ``local`` coordinate of 0 or ``b``) may also have been found by
    the neighbour across it. Both copies lie on the same lattice edge, so the edge names them: two
    exact integer coordinates and the floor of the third (float32 rounding makes the third differ
    in its last bits). Vertices within 1e-4 voxels of a voxel centre are named by that voxel.
    """
    same = np.arange(len(lattice))
    seam = np.nonzero(np.any((local == 0) | (local == b), axis=1))[0]
    if len(seam) == 0:
        return same
    point = lattice[seam]
    nearest = np.rint(point)
    off = np.abs(point - nearest)
    axis = np.argmax(off, axis=1)
    corner = off[np.arange(len(point)), axis] < 1e-4
    name = nearest.astype(np.int64)
    along = ~corner
    name[along, axis[along]] = np.floor(point[along, axis[along]]).astype(np.int64)
    kind = np.where(corner, 3, axis)  # the edge's axis, or 3 for a voxel centre
    name -= name.min(axis=0)
    span = name.max(axis=0) + 1
    code = ((kind * span[0] + name[:, 0]) * span[1] + name[:, 1]) * span[2] + name[:, 2]
    _, first, inverse = np.unique(code, return_index=True, return_inverse=True)
    same[seam] = seam[first[inverse]]
    return same


class BlockIndex:
    """Finds blocks by their keys, with no Python loop: a dense table of rows over the keys'
    bounding box when it has at most ``dense_limit`` cells, else a sorted table of the keys' codes."""

    def __init__(self, keys: np.ndarray, dense_limit: int = 1 << 24):
        self.low = keys.min(axis=0)
        self.span = keys.max(axis=0) - self.low + 3  # room for keys one past either end
        codes = self._code(keys)
        self.table = None
        if int(np.prod(self.span)) <= dense_limit:
            self.table = np.full(int(np.prod(self.span)) + 1, -1, np.int64)  # the last cell: "outside"
            self.table[codes] = np.arange(len(keys))
        else:
            self.order = np.argsort(codes)
            self.codes = codes[self.order]

    def _code(self, keys: np.ndarray) -> np.ndarray:
        k = keys - self.low + 1
        return (k[:, 0] * self.span[1] + k[:, 1]) * self.span[2] + k[:, 2]

    def rows(self, keys: np.ndarray) -> np.ndarray:
        """The row of each key in the table, -1 where it is absent."""
        inside = np.all((keys >= self.low - 1) & (keys <= self.low + self.span - 2), axis=1)
        wanted = np.where(inside, self._code(np.where(inside[:, None], keys, self.low)), -1)
        if self.table is not None:
            return self.table[wanted]  # -1 reads the last cell
        at = np.minimum(np.searchsorted(self.codes, wanted), len(self.codes) - 1)
        return np.where(self.codes[at] == wanted, self.order[at], -1)


#: The neighbours whose first voxel layers pad a block, as block-key offsets.
PAD_OFFSETS = ((1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, 0, 1), (0, 1, 1), (1, 1, 1))
#: Column of PAD_OFFSETS for the offset (x, y, z) in {0, 1}^3 at index 4x + 2y + z; -1: the block itself.
NEIGHBOUR_COLUMN = np.array([-1] + [PAD_OFFSETS.index((o >> 2, (o >> 1) & 1, o & 1)) for o in range(1, 8)])


def pad_blocks(arrays: list[np.ndarray], fills: list, neighbours: np.ndarray, blocks: np.ndarray,
               rows: int | None = None) -> list[np.ndarray]:
    """Blocks ``blocks`` of each ``(N, b, b, b)`` array, padded to ``(b+1)^3`` with the first voxel
    layers of their neighbours at :data:`PAD_OFFSETS` (``neighbours``: ``(N, 7)`` rows, -1 where
    none is allocated, which reads ``fills``), followed by blocks of ``fills`` up to ``rows``."""
    n, b = len(blocks), arrays[0].shape[1]
    rows = n if rows is None else rows
    padded = [np.full((rows, b + 1, b + 1, b + 1), fill, a.dtype) for a, fill in zip(arrays, fills)]
    for out, a in zip(padded, arrays):
        out[:n, :b, :b, :b] = a[blocks]
    for column, offset in enumerate(PAD_OFFSETS):
        source = neighbours[blocks, column]
        found = np.nonzero(source >= 0)[0]
        into = tuple(b if d else slice(0, b) for d in offset)  # the padding layer along each offset axis
        take = tuple(0 if d else slice(0, b) for d in offset)  # the neighbour's first layer
        for out, a in zip(padded, arrays):
            out[(found,) + into] = a[(source[found],) + take]
    return padded


def finish_mesh(vertices: np.ndarray, faces: np.ndarray, colors, to_world, config: MeshConfig, labels=None,
            observed=None) -> Mesh:
    """Drops faces whose corners coincide and small pieces, then unused vertices; to the world frame.

    Every mesh the toolkit extracts ends here. ``vertices``: (N, 3) voxel coordinates; ``colors``
    (N, 3) uint8, ``labels`` (N,) uint8 and ``observed`` (N,) bool per vertex, or None."""
    a, b, c = faces.T
    flat = (a == b) | (b == c) | (a == c)
    # Distinct vertices coincide only where distinct lattice edges meet: at voxel centres.
    at_centre = np.all(vertices == np.rint(vertices), axis=1)
    maybe = np.nonzero(at_centre[a] | at_centre[b] | at_centre[c])[0]
    if len(maybe):
        corners = vertices[faces[maybe]]
        flat[maybe] |= (np.all(corners[:, 0] == corners[:, 1], axis=1) | np.all(corners[:, 1] == corners[:, 2], axis=1)
                        | np.all(corners[:, 0] == corners[:, 2], axis=1))
    faces = faces[~flat]
    if config.min_component_faces > 0:
        faces = drop_small_components(faces, len(vertices), config.min_component_faces)
    used = np.zeros(len(vertices), bool)
    used[faces] = True
    remap = np.cumsum(used) - 1
    points = to_world(vertices[used])
    # skimage winds faces counter-clockwise seen from the side where the field grows: free space.
    return Mesh(points.astype(np.float32), remap[faces].astype(np.int32),
                colors[used] if colors is not None else None, labels[used] if labels is not None else None,
                observed[used] if observed is not None else None)


def observed_cells(observed: np.ndarray, axes=(0, 1, 2)) -> np.ndarray:
    """The mask that makes scikit-image's ``marching_cubes`` visit only the cells whose eight
    corners are all observed.

    scikit-image visits the cell with lower corner (i, j, k) when ``mask[i + 1, j + 1, k + 1]``
    holds (checked in tests/viz/test_mesh.py), so the mask is ``observed`` eroded towards
    higher indices along ``axes``.
    """
    cells = observed.copy()
    for axis in axes:
        lower = [slice(None)] * cells.ndim
        upper = [slice(None)] * cells.ndim
        lower[axis], upper[axis] = slice(None, -1), slice(1, None)
        cells[tuple(upper)] &= cells[tuple(lower)]  # numpy buffers overlapping in-place operands
        first = [slice(None)] * cells.ndim
        first[axis] = 0
        cells[tuple(first)] = False  # no cell has its upper corner on the first layer
    return cells


def _marching_cubes_cells(volume: np.ndarray, cells: np.ndarray):
    """Vertices (N, 3) in voxel coordinates and faces (M, 3) of the zero crossings in the cells that
    ``cells`` (see :func:`observed_cells`) lets scikit-image visit."""
    from skimage.measure import marching_cubes

    empty = np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64)
    if min(volume.shape) < 2 or not (volume < 0).any() or volume.max() < 0:
        return empty  # no zero crossing anywhere
    try:
        # allow_degenerate=True skips scikit-image's vertex merging pass; the few zero-area faces
        # (where the surface passes exactly through a voxel centre) are dropped by finish_mesh.
        vertices, faces, _, _ = marching_cubes(volume, level=0.0, allow_degenerate=True, mask=cells)
    except RuntimeError:  # no crossing in any observed cell
        return empty
    return vertices, faces


def drop_small_components(faces: np.ndarray, n_vertices: int, min_faces: int) -> np.ndarray:
    """The faces of the edge-connected pieces that have at least ``min_faces`` faces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(faces) == 0:
        return faces
    rows = np.concatenate([faces[:, 0], faces[:, 1]])  # two edges connect a face's three corners
    cols = np.concatenate([faces[:, 1], faces[:, 2]])
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_vertices, n_vertices))
    _, piece = connected_components(graph, directed=False)
    sizes = np.bincount(piece[faces[:, 0]])
    return faces[sizes[piece[faces[:, 0]]] >= min_faces]
