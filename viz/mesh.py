"""Marching cubes (scikit-image) on dense grids into coloured triangle meshes."""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from reconstruct.runtime.errors import InputError
from reconstruct.types import TRUNCATION_VOXELS, BlockGrid, VoxelGrid
from semantics.labels import CLASSES, NUM_CLASSES

log = logging.getLogger(__name__)


#: Vertex colours of a completed mesh (:attr:`MeshConfig.color`).
MESH_COLORS = ("rgb", "semantic")
#: Surfaces of a completion that can be meshed (:attr:`MeshConfig.completion_surface`).
COMPLETION_SURFACES = ("tdf", "signed")
#: A completed mesh's vertex is ``observed`` when its voxel lies within this many voxels (in each
#: axis: a cube around it) of the fused surface (see :func:`observed_surface`). Not a bound on the
#: fused TSDF itself: a projective TSDF overstates the distance to surfaces seen at a slant (by
#: 1 / cos of the angle of incidence), where its zero crossing is still in place.
OBSERVED_SURFACE_VOXELS = 1

@dataclass
class MeshConfig:
    """How a fused grid, or a completion of it, becomes a display mesh."""

    min_weight: float = 3.0
    """Only voxels fused from at least this many frames carry surface (Open3D's default, 3)."""
    min_component_faces: int = 200
    """Connected pieces with fewer faces are dropped as sensor noise (0 keeps everything)."""
    min_completed_faces: int = 100
    """Pieces of completed surface (the faces with a completed vertex, connected among themselves)
    with fewer faces (about 0.1 m^2 at 4.7 cm) are dropped, whether or not they touch observed
    surface: the specks a restrained completion leaves (0 keeps them)."""
    max_hole_voxels: float = 2.0
    """Completed faces that the confidence rule alone drops (``CompletionResult.unsure``) are kept
    where they form a piece enclosed by the surface that is kept and no vertex of it lies farther
    than this (voxels, along the surface) from that surface: the holes and slits that a confidence
    wavering about its threshold punches into a surface the rest of the network places, which
    follow the voxel groups (0: every such face is dropped)."""
    color: str = "rgb"
    """Vertex colours of a completed mesh: 'rgb' (the fused colour, carried from the nearest fused
    voxel into completed regions) or 'semantic' (``semantics.PALETTE`` by vertex label). A fused
    mesh, which has no labels, is always coloured 'rgb'."""
    completion_surface: str = "signed"
    """The surface of a completion that is meshed: 'signed' (the zero level of
    :func:`signed_completion_field`: the fused TSDF where the input saw the surface, the predicted
    TDF signed by free space elsewhere; one surface, in place) or 'tdf' (the predicted TDF at its
    iso-level of 1 voxel, the paper's extraction: a shell about a voxel off either side of each
    surface). With the target as a perfect completion, 'signed' lands nearer the complete mesh
    and less of it in observed free space (``benchmarks/bench_extraction.py``;
    ``docs/results/``)."""

    def __post_init__(self):
        if self.color not in MESH_COLORS:
            raise InputError(f"mesh color must be one of {', '.join(MESH_COLORS)}, got {self.color!r}")
        if self.completion_surface not in COMPLETION_SURFACES:
            raise InputError(f"completion_surface must be one of {', '.join(COMPLETION_SURFACES)}, "
                             f"got {self.completion_surface!r}")


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh in metres, in the input's world frame."""

    vertices: np.ndarray  #: (N, 3) float32 metres
    faces: np.ndarray  #: (M, 3) int32 vertex indices, counter-clockwise seen from outside (free space)
    colors: np.ndarray | None = None  #: (N, 3) uint8 RGB per vertex
    labels: np.ndarray | None = None  #: (N,) uint8 semantic class per vertex (semantics.CLASSES)
    #: (N,) bool per vertex of a completed mesh: True where the input saw the surface, False where it
    #: was completed (:func:`extract_completion_mesh`); None for meshes that are all input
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
    return _finish(vertices, faces, colors, grid.voxel_to_world, config)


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
    blocks rather than of their bounding box (7M voxels instead of 40M for the HoloLens room at 2 cm).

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
    return _finish(lattice, faces, colors, blocks.voxel_to_world, config)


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
    bounding box when it has at most ``dense_limit`` cells (a room at 2 cm: 82k), else a sorted
    table of the keys' codes."""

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


def _finish(vertices: np.ndarray, faces: np.ndarray, colors, to_world, config: MeshConfig, labels=None,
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
        # (where the surface passes exactly through a voxel centre) are dropped by _finish.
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


def enclosed_holes(vertices: np.ndarray, faces: np.ndarray, dropped: np.ndarray, fixed: np.ndarray,
                   max_width: float) -> np.ndarray:
    """(F,) bool: the ``dropped`` faces that fill a hole in the rest. A hole is a piece of dropped
    faces (connected by shared edges) with none of them ``fixed``, no edge that only one face of
    the whole mesh uses (its rim is kept surface all round), and no vertex farther than
    ``max_width`` (the units of ``vertices``, along the piece's edges) from a vertex of a kept face."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components, dijkstra

    holes = np.zeros(len(faces), bool)
    chosen = np.flatnonzero(dropped)
    if len(chosen) == 0 or len(chosen) == len(faces):
        return holes
    n = np.int64(len(vertices))
    corners = np.asarray(faces, np.int64)
    pairs = np.sort(np.stack([corners[:, [0, 1]], corners[:, [1, 2]], corners[:, [2, 0]]], axis=1), axis=2)
    unique, edge, uses = np.unique(pairs[..., 0] * n + pairs[..., 1], return_inverse=True, return_counts=True)
    edge = edge.reshape(len(faces), 3)  # the edge ids of each face
    # dropped faces joined through their shared edges: a graph of those faces and their edges
    local = edge[chosen]
    ids, slot = np.unique(local, return_inverse=True)
    rows = np.repeat(np.arange(len(chosen)), 3)
    size = len(chosen) + len(ids)
    links = coo_matrix((np.ones(rows.size, np.int8), (rows, len(chosen) + slot.ravel())), shape=(size, size))
    _, piece = connected_components(links, directed=False)
    piece = piece[: len(chosen)]
    bad = np.bincount(piece, weights=fixed[chosen] | (uses[local] == 1).any(axis=1)) > 0
    candidate = chosen[~bad[piece]]
    if len(candidate) == 0:
        return holes
    # the distance of each candidate vertex from the kept surface, along the candidates' edges
    code = unique[np.unique(edge[candidate])]
    pairs = np.stack([code // n, code % n], axis=1)
    kept = np.zeros(len(vertices), bool)
    kept[faces[~dropped].ravel()] = True
    length = np.linalg.norm(vertices[pairs[:, 0]] - vertices[pairs[:, 1]], axis=1) + 1e-9
    graph = coo_matrix((length, (pairs[:, 0], pairs[:, 1])), shape=(len(vertices), len(vertices))).tocsr()
    seeds = np.intersect1d(np.flatnonzero(kept), pairs.ravel())
    distance = np.full(len(vertices), np.inf)
    if len(seeds):
        distance = dijkstra(graph, directed=False, indices=seeds, min_only=True, limit=max_width + 1e-6)
    own = piece[~bad[piece]]  # the piece of each candidate face
    far = np.zeros(len(piece), bool)
    np.logical_or.at(far, own.repeat(3), ~(distance[faces[candidate].ravel()] <= max_width))
    holes[candidate] = ~far[own]
    return holes


def extract_completion_mesh(result, config: MeshConfig | None = None) -> Mesh:
    """The completed surface of a :class:`complete.CompletionResult` as a mesh in the world frame,
    with a label, an ``observed`` flag and a colour per vertex, finished like the fused meshes
    (:func:`_finish`: no zero-area faces, no pieces smaller than ``config.min_component_faces``).

    The surface is ``config.completion_surface``: the predicted TDF at ``result.iso_level``
    ('tdf'), or the zero level of :func:`signed_completion_field` ('signed'). Each vertex lies on
    a lattice edge between two voxels; its *voxel* is the end nearer the meshed surface (the
    smaller predicted TDF for 'tdf', the smaller |field| for 'signed'), and gives it

    * ``labels``: the predicted class of that voxel, or where the prediction calls it empty (the
      signed surface follows the fused TSDF where the input saw it, which the prediction may place
      a voxel off), that of the nearest voxel with a class (:func:`carried_labels`);
    * ``observed``: True when the input saw the surface there: the voxel lies within a voxel
      (26-neighbours) of a voxel next to the fused surface, a sign change of the fused TSDF
      between two voxels fused from at least ``config.min_weight`` frames, where the fused mesh
      lies (:func:`observed_surface`); False on completed surface (in unobserved space, or in
      observed free space);
    * ``colors``: ``config.color`` 'rgb', the fused colour of the voxel, or where it was never fused,
      that of the nearest fused voxel (:func:`carried_colors`; None when the grid has no colour);
      'semantic', the palette colour of the label.

    Where ``result.allowed`` is set (:func:`complete.restraint.restrain`), the faces with a
    completed vertex whose voxel it does not allow are dropped, except the small holes that the
    confidence rule alone would punch into kept surface (:func:`enclosed_holes`,
    ``config.max_hole_voxels``); then the pieces of completed surface smaller than
    ``config.min_completed_faces``.
    """
    from skimage.measure import marching_cubes

    config = config or MeshConfig()
    tdf, grid = np.asarray(result.tdf, np.float32), result.grid
    if config.completion_surface == "signed":
        field, level = signed_completion_field(tdf, grid.tsdf, grid.known, result.iso_level), 0.0
        closeness = np.abs(field)
    else:
        field, level, closeness = tdf, float(result.iso_level), tdf
    if min(field.shape) < 2 or field.min() > level or field.max() < level:
        return Mesh.empty()
    vertices, faces, _, _ = marching_cubes(field, level=level, allow_degenerate=False)
    voxel = surface_voxel(vertices, closeness)
    labels = carried_labels(result.labels, voxel)
    observed = observed_surface(grid, config.min_weight)[voxel]
    allowed = getattr(result, "allowed", None)
    if allowed is not None:
        # a completed vertex where the completion may not add surface drops every face it is on
        barred = ~observed & ~np.asarray(allowed, bool)[voxel]
        dropped = barred[faces].any(axis=1)
        unsure = getattr(result, "unsure", None)
        if unsure is not None and config.max_hole_voxels > 0:
            fixed = (barred & ~np.asarray(unsure, bool)[voxel])[faces].any(axis=1)
            dropped &= ~enclosed_holes(vertices, faces, dropped, fixed, config.max_hole_voxels)
        faces = faces[~dropped]
    if config.min_completed_faces > 0:
        completed = (~observed)[faces].any(axis=1)
        kept = drop_small_components(faces[completed], len(vertices), config.min_completed_faces)
        faces = np.concatenate([faces[~completed], kept])
    if config.color == "semantic":
        from semantics.palette import PALETTE

        colors = PALETTE[labels]
    else:
        colors = carried_colors(grid, voxel)
    # The fields grow away from the surface (into free space for 'signed'), so faces wind
    # counter-clockwise seen from that side.
    return _finish(vertices, faces, colors, grid.voxel_to_world, config, labels, observed)


def surface_voxel(vertices: np.ndarray, closeness: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (i, j, k) index arrays of each marching-cubes vertex's voxel: of the two voxels at the ends
    of the lattice edge that the (N, 3) voxel-coordinate vertex lies on, the one where ``closeness``
    (an (X, Y, Z) distance to the meshed surface) is smaller; the voxel itself for a vertex on a
    voxel centre."""
    shape = np.array(closeness.shape) - 1
    low = np.clip(np.floor(vertices).astype(np.int64), 0, shape)
    high = np.clip(np.ceil(vertices).astype(np.int64), 0, shape)
    take_high = closeness[tuple(high.T)] < closeness[tuple(low.T)]
    chosen = np.where(take_high[:, None], high, low)
    return chosen[:, 0], chosen[:, 1], chosen[:, 2]


def observed_surface(grid: VoxelGrid, min_weight: float) -> np.ndarray:
    """(X, Y, Z) bool: the voxels near a surface that the input saw. The fused surface is where the
    fused TSDF changes sign (< 0 against >= 0, as marching cubes reads it) between two 6-neighbours
    that were both fused from at least ``min_weight`` frames (``known``, for a grid without
    weights): the cells that :func:`extract_mesh` meshes. The voxels at the ends of those edges,
    grown by :data:`OBSERVED_SURFACE_VOXELS` in every direction (26-neighbours), are observed. A
    completed mesh's vertex is ``observed`` when its voxel is one of them."""
    seen = grid.weight >= min_weight if grid.weight is not None else grid.known
    behind = grid.tsdf < 0
    near = np.zeros(grid.shape, bool)
    for lo, hi in _neighbour_slices():
        crossing = seen[lo] & seen[hi] & (behind[lo] != behind[hi])
        near[lo] |= crossing
        near[hi] |= crossing
    for _ in range(OBSERVED_SURFACE_VOXELS):  # a cube of growth: one voxel along each axis in turn
        for lo, hi in _neighbour_slices():
            grown = near.copy()
            grown[lo] |= near[hi]
            grown[hi] |= near[lo]
            near = grown
    return near


def _neighbour_slices():
    """For each axis, the (lower, upper) slices that pair every voxel with its +1 neighbour."""
    for axis in range(3):
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        yield tuple(lo), tuple(hi)


def carried_labels(labels: np.ndarray, voxel: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """(N,) uint8 class ids of the voxels ``voxel``: a voxel's own, or where it is empty (0), that of
    the nearest voxel (Euclidean) with a class, so that no vertex of a surface is labelled empty
    (unchanged where no voxel has a class)."""
    out = np.asarray(labels)[voxel].astype(np.uint8)
    empty = out == 0
    solid = np.asarray(labels) > 0
    if empty.any() and solid.any():
        from scipy import ndimage

        nearest = ndimage.distance_transform_edt(~solid, return_distances=False, return_indices=True)
        source = tuple(axis[tuple(v[empty] for v in voxel)] for axis in nearest)
        out[empty] = np.asarray(labels)[source]
    return out


def carried_colors(grid: VoxelGrid, voxel: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray | None:
    """(N, 3) uint8 fused colour for the voxels ``voxel`` ((i, j, k) index arrays): a voxel's own
    where it was fused (weight > 0; ``known`` within the truncation band for a grid without
    weights), else the colour of the nearest fused voxel (Euclidean, in voxels), so completed
    surface takes the colour of the observed surface next to it. None when the grid has no colour;
    the colour is unchanged where no voxel was fused at all."""
    if grid.color is None:
        return None
    if grid.weight is not None:
        fused = grid.weight > 0
    else:
        fused = grid.known & (np.abs(grid.tsdf) < TRUNCATION_VOXELS)
    colors = grid.color[voxel]
    missing = ~fused[voxel]
    if missing.any() and fused.any():
        from scipy import ndimage

        # int32 indices of the nearest fused voxel, for every voxel (12 bytes a voxel, for one call)
        nearest = ndimage.distance_transform_edt(~fused, return_distances=False, return_indices=True)
        source = tuple(axis[tuple(v[missing] for v in voxel)] for axis in nearest)
        colors[missing] = grid.color[source]
    return colors


#: A TDF (voxels) below this at a minimum along an axis marks a surface that the network places
#: without reaching 0 (:func:`signed_completion_field`).
HEDGED_SURFACE_VOXELS = 0.75
#: How much higher the TDF must be on both sides of such a minimum, voxels.
HEDGED_RISE_VOXELS = 0.25
#: A pocket of the predicted TDF (voxels at or above the iso-level, enclosed by lower ones) that
#: stays under iso + this and touches space outside is outside too (:func:`signed_completion_field`).
HEDGED_POCKET_VOXELS = 0.5


def _descend(outside: np.ndarray, tdf: np.ndarray, iso: float) -> np.ndarray:
    """``outside`` grown down to the surface: the voxels in front of it (TDF below ``iso``) are
    reached from outside by steps on which the TDF falls, so the sign changes near the surface,
    not a voxel before it. A unit step that crosses the surface joins two voxels whose distances
    sum to at most 1, so stopping at 0.5 voxels never crosses it."""
    for _ in range(3 * int(np.ceil(iso)) + 3):
        grown = outside.copy()
        for axis in range(3):
            for step in (1, -1):
                src = [slice(None)] * 3
                dst = [slice(None)] * 3
                src[axis], dst[axis] = (slice(None, -1), slice(1, None)) if step == 1 else (slice(1, None), slice(None, -1))
                src, dst = tuple(src), tuple(dst)
                grown[dst] |= outside[src] & (tdf[src] > tdf[dst]) & (tdf[dst] >= 0.5)
        if (grown == outside).all():
            break
        outside = grown
    return outside


def _axis_minimum(tdf: np.ndarray) -> np.ndarray:
    """(X, Y, Z) bool voxels where ``tdf`` is at a minimum along some axis, both neighbours on it
    at least :data:`HEDGED_RISE_VOXELS` higher (never at the grid's border). Across a surface
    the TDF rises a voxel a voxel on both sides; past a convex surface, along it, far less."""
    minimum = np.zeros(tdf.shape, bool)
    for axis in range(3):
        inner = [slice(None)] * 3
        inner[axis] = slice(1, -1)
        before, after = list(inner), list(inner)
        before[axis], after[axis] = slice(None, -2), slice(2, None)
        mid, lo, hi = tdf[tuple(inner)], tdf[tuple(before)], tdf[tuple(after)]
        minimum[tuple(inner)] |= (lo - mid >= HEDGED_RISE_VOXELS) & (hi - mid >= HEDGED_RISE_VOXELS)
    return minimum


def signed_completion_field(tdf: np.ndarray, tsdf: np.ndarray, known: np.ndarray, iso: float = 1.0) -> np.ndarray:
    """A signed distance (voxels, positive in free space) whose zero level is one surface, from a
    completion's unsigned TDF and the fused input it completed.

    An unsigned field has no inside: its iso-level ``iso`` wraps every surface in a shell, one
    voxel off on both sides, which doubles thin structures. The sign comes from free space
    instead: the voxels with ``tdf >= iso`` that are connected (6-neighbours) to space the input
    observed as free (``known`` and ``tsdf >= iso``) or to the grid's border (the space around the
    scan, which no solid encloses) are outside (+TDF), and so are the voxels
    reached from them by steps on which the TDF falls, down to 0.5 voxels; every other voxel is
    inside or behind a surface (-TDF), and so is a voxel of a hedged surface: one where the TDF is
    below :data:`HEDGED_SURFACE_VOXELS` and at a minimum along one of the grid's axes
    (:func:`_axis_minimum`), where the network places a surface but not sharply
    (its voxel groups disagree by a few tenths of a voxel), and which would otherwise read
    outside on both sides, a hole in the surface. A free piece that touches the outside and
    whose TDF stays under ``iso`` + :data:`HEDGED_POCKET_VOXELS` is outside too: a pocket that a
    hedged surface cuts off (the interior of a solid reaches deeper), which would otherwise
    stand as a bubble on that surface. Where the input observed the surface (``known`` and
    ``|tsdf| < 3``), the fused TSDF itself is used, so observed surfaces keep their place and
    observed free space never holds a completed surface; both fields read positive in front of
    a surface and negative behind it, so no seam or second layer forms where they meet.
    """
    from scipy import ndimage

    tdf = np.asarray(tdf, np.float32)
    tsdf = np.asarray(tsdf, np.float32)
    free = tdf >= iso
    pieces, _ = ndimage.label(free)
    border = np.zeros(free.shape, bool)
    border[[0, -1]] = border[:, [0, -1]] = border[:, :, [0, -1]] = True
    seeds = np.unique(pieces[free & ((known & (tsdf >= iso)) | border)])
    outside = np.isin(pieces, seeds[seeds > 0])
    outside = _descend(outside, tdf, iso)
    # A shallow pocket (TDF under iso + HEDGED_POCKET_VOXELS throughout) that only a hedged surface
    # cuts off from the outside is part of it: the interior of a solid reaches deeper.
    pocket = free & ~outside
    if pocket.any():
        touching = pocket & ndimage.binary_dilation(outside, structure=ndimage.generate_binary_structure(3, 1))
        deepest = np.zeros(pieces.max() + 1, np.float32)
        np.maximum.at(deepest, pieces[pocket], tdf[pocket])
        touches = np.bincount(pieces[touching], minlength=len(deepest)) > 0
        shallow = touches & (deepest < iso + HEDGED_POCKET_VOXELS)  # label 0 (not free) never touches
        if shallow.any():
            outside = _descend(outside | (pocket & shallow[pieces]), tdf, iso)
    outside &= ~(_axis_minimum(tdf) & (tdf < HEDGED_SURFACE_VOXELS))
    field = np.where(outside, tdf, -tdf)
    observed = known & (np.abs(tsdf) < TRUNCATION_VOXELS)
    field[observed] = tsdf[observed]
    return field
