"""A completion as a mesh: the surface of the predicted TDF, signed by the scan's free space, with
the labels, colours and ``observed`` flags of its vertices, where the restraint rules allow it.

:func:`mesh_completion` restrains a completion and meshes it as the pipeline does
(:class:`complete.config.CompletionConfig`); :func:`extract_completion_mesh` meshes one already
restrained (or not at all). Grid axes: x, y, z with y up; voxel units. The meshes are in the
grid's world frame (:class:`viz.mesh.Mesh`).
"""
from __future__ import annotations

import numpy as np

from complete.config import CompletionConfig
from complete.restraint import restrain
from complete.types import CompletionResult
from reconstruct.types import TRUNCATION_VOXELS, VoxelGrid
from viz.mesh import Mesh, MeshConfig, drop_small_components, finish_mesh

#: A completed mesh's vertex is ``observed`` when its voxel lies within this many voxels (in each
#: axis: a cube around it) of the fused surface (see :func:`observed_surface`). Not a bound on the
#: fused TSDF itself: a projective TSDF overstates the distance to surfaces seen at a slant (by
#: 1 / cos of the angle of incidence), where its zero crossing is still in place.
OBSERVED_SURFACE_VOXELS = 1


def mesh_completion(completion: CompletionResult, config: CompletionConfig | None = None,
                    mesh: MeshConfig | None = None) -> tuple[CompletionResult, Mesh]:
    """``completion`` restrained by ``config.restraint`` (:func:`complete.restraint.restrain`) and
    its mesh (:func:`extract_completion_mesh`): what a completed scan shows."""
    config = config or CompletionConfig()
    restrained = restrain(completion, config.restraint)
    return restrained, extract_completion_mesh(restrained, config, mesh)


def extract_completion_mesh(result: CompletionResult, config: CompletionConfig | None = None,
                            mesh: MeshConfig | None = None) -> Mesh:
    """The completed surface of a :class:`complete.CompletionResult` as a mesh in the world frame,
    with a label, an ``observed`` flag and a colour per vertex, finished like the fused meshes
    (:func:`viz.mesh.finish_mesh`: no zero-area faces, no pieces smaller than
    ``mesh.min_component_faces``).

    The surface is ``config.surface``: the predicted TDF at ``result.iso_level``
    ('tdf'), or the zero level of :func:`signed_completion_field` ('signed'). Each vertex lies on
    a lattice edge between two voxels; its *voxel* is the end nearer the meshed surface (the
    smaller predicted TDF for 'tdf', the smaller |field| for 'signed'), and gives it

    * ``labels``: the predicted class of that voxel, or where the prediction calls it empty (the
      signed surface follows the fused TSDF where the input saw it, which the prediction may place
      a voxel off), that of the nearest voxel with a class (:func:`carried_labels`);
    * ``observed``: True when the input saw the surface there: the voxel lies within a voxel
      (26-neighbours) of a voxel next to the fused surface, a sign change of the fused TSDF
      between two voxels fused from at least ``mesh.min_weight`` frames, where the fused mesh
      lies (:func:`observed_surface`); False on completed surface (in unobserved space, or in
      observed free space);
    * ``colors``: ``mesh.color`` 'rgb', the fused colour of the voxel, or where it was never fused,
      that of the nearest fused voxel (:func:`carried_colors`; None when the grid has no colour);
      'semantic', the palette colour of the label.

    Where ``result.allowed`` is set (:func:`complete.restraint.restrain`), the faces with a
    completed vertex whose voxel it does not allow are dropped, except the small holes that the
    confidence rule alone would punch into kept surface (:func:`enclosed_holes`,
    ``config.max_hole_voxels``); then the pieces of completed surface smaller than
    ``config.min_completed_faces``.
    """
    from skimage.measure import marching_cubes

    config = config or CompletionConfig()
    mesh = mesh or MeshConfig()
    tdf, grid = np.asarray(result.tdf, np.float32), result.grid
    if config.surface == "signed":
        field, level = signed_completion_field(tdf, grid.tsdf, grid.known, result.iso_level), 0.0
        closeness = np.abs(field)
    else:
        field, level, closeness = tdf, float(result.iso_level), tdf
    if min(field.shape) < 2 or field.min() > level or field.max() < level:
        return Mesh.empty()
    vertices, faces, _, _ = marching_cubes(field, level=level, allow_degenerate=False)
    voxel = surface_voxel(vertices, closeness)
    labels = carried_labels(result.labels, voxel)
    observed = observed_surface(grid, mesh.min_weight)[voxel]
    allowed = result.allowed
    if allowed is not None:
        # a completed vertex where the completion may not add surface drops every face it is on
        barred = ~observed & ~np.asarray(allowed, bool)[voxel]
        dropped = barred[faces].any(axis=1)
        unsure = result.unsure
        if unsure is not None and config.max_hole_voxels > 0:
            fixed = (barred & ~np.asarray(unsure, bool)[voxel])[faces].any(axis=1)
            dropped &= ~enclosed_holes(vertices, faces, dropped, fixed, config.max_hole_voxels)
        faces = faces[~dropped]
    if config.min_completed_faces > 0:
        completed = (~observed)[faces].any(axis=1)
        kept = drop_small_components(faces[completed], len(vertices), config.min_completed_faces)
        faces = np.concatenate([faces[~completed], kept])
    if mesh.color == "semantic":
        from semantics.palette import PALETTE

        colors = PALETTE[labels]
    else:
        colors = carried_colors(grid, voxel)
    # The fields grow away from the surface (into free space for 'signed'), so faces wind
    # counter-clockwise seen from that side.
    return finish_mesh(vertices, faces, colors, grid.voxel_to_world, mesh, labels, observed)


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
    weights): the cells that :func:`viz.mesh.extract_mesh` meshes. The voxels at the ends of those
    edges,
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
