"""Where a completion's completed surface lies, against a reference scan of the same room.

Completed surface is a guess; these scores say how much of it a reference (a whole scan of the
room, for example) confirms, and how much lies where the reference shows nothing can be: in space
it saw through, below its floor, outside the room. Exact point-to-mesh distances come through
:mod:`reconstruct.distance` (Open3D), which is why these live apart from :mod:`.metrics`.
"""
from __future__ import annotations

import numpy as np

from complete.evaluation.metrics import FREE_VOXELS
from reconstruct.distance import surface_distance


def completed_faces(mesh) -> np.ndarray:
    """The faces of a completed mesh that are completed surface: all three vertices ``observed`` 0
    (:class:`viz.mesh.Mesh`; none for a mesh without the flag)."""
    observed = getattr(mesh, "observed", None)
    if observed is None:
        return np.zeros((0, 3), np.int64)
    return np.asarray(mesh.faces)[~np.asarray(observed, bool)[np.asarray(mesh.faces)].any(axis=1)]


def completed_surface_points(points: np.ndarray, ref_vertices: np.ndarray, ref_faces: np.ndarray, ref_grid,
                             aligned_from_world: np.ndarray, threshold: float = 0.05) -> dict[str, np.ndarray]:
    """Where each point of a completion's completed surface lies, against a reference scan of the
    same room: (N,) bool arrays ``near`` (within ``threshold`` of the reference mesh), ``known``
    (the reference's voxel there is known: it can confirm or refute the point), ``seen_free``,
    ``below_floor`` and ``outside_room``, as :func:`completed_surface_scores` defines them."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    m = ref_grid.grid_from_world
    ijk = np.rint(points @ m[:3, :3].T + m[:3, 3]).astype(np.int64)
    inside = np.all((ijk >= 0) & (ijk < np.array(ref_grid.shape)), axis=1)
    known, free = np.zeros(len(points), bool), np.zeros(len(points), bool)
    i, j, k = ijk[inside].T
    known[inside] = ref_grid.known[i, j, k]
    free[inside] = ref_grid.known[i, j, k] & (ref_grid.tsdf[i, j, k] >= FREE_VOXELS)
    near = (surface_distance(ref_vertices, ref_faces, points) <= threshold if len(points)
            else np.zeros(0, bool))
    a = np.asarray(aligned_from_world, np.float64)
    aligned = points @ a[:3, :3].T + a[:3, 3]
    observed = ref_grid.voxel_to_world(np.argwhere(ref_grid.known))
    room = observed @ a[:3, :3].T + a[:3, 3]
    lo, hi = room.min(axis=0) - threshold, room.max(axis=0) + threshold
    return {"near": near, "known": known, "seen_free": free, "below_floor": aligned[:, 1] < -threshold,
            "outside_room": np.any((aligned < lo) | (aligned > hi), axis=1)}


def completed_surface_scores(points: np.ndarray, ref_vertices: np.ndarray, ref_faces: np.ndarray, ref_grid,
                             aligned_from_world: np.ndarray, threshold: float = 0.05) -> dict[str, float]:
    """Where a completion's completed surface lies, against a reference scan of the same room.

    ``points``: (N, 3) world samples of the completed surface (metres); the reference: its mesh and
    its grid (a :class:`reconstruct.types.VoxelGrid`: what the whole scan observed), and the 4x4
    transform to its gravity-aligned frame (y up, floor at y = 0). Returns shares of the points:

    * ``accuracy``: within ``threshold`` of the reference mesh, of the points the reference can
      confirm or refute (its voxel there is known); ``confirmable``: the share of those;
    * ``seen_free``: in space the reference observed as free (:data:`FREE_VOXELS` or more in front
      of its surface): surface that the whole scan saw through;
    * ``below_floor``: more than ``threshold`` below its floor;
    * ``outside_room``: more than ``threshold`` outside the box of the voxels it observed.

    NaN for no points (each point's readings: :func:`completed_surface_points`)."""
    keys = ("accuracy", "confirmable", "seen_free", "below_floor", "outside_room")
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) == 0:
        return {k: float("nan") for k in keys}
    p = completed_surface_points(points, ref_vertices, ref_faces, ref_grid, aligned_from_world, threshold)
    known = p["known"]
    return {"accuracy": float(p["near"][known].mean()) if known.any() else float("nan"),
            "confirmable": float(known.mean()), "seen_free": float(p["seen_free"].mean()),
            "below_floor": float(p["below_floor"].mean()), "outside_room": float(p["outside_room"].mean())}


def _edge_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (E, 2) sorted vertex pairs of a triangle mesh's edges and how many faces use each."""
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    return np.unique(edges, axis=0, return_counts=True)


def boundary_loops(faces: np.ndarray, edges: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(L,) edge counts of the boundary loops of a triangle mesh: the connected groups of edges
    that only one face uses (the rims of its holes and of its outer border). ``edges``: the
    mesh's :func:`_edge_counts`, when already at hand."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(np.asarray(faces).reshape(-1, 3)) == 0:
        return np.zeros(0, np.int64)
    unique, counts = _edge_counts(faces) if edges is None else edges
    rim = unique[counts == 1]
    if len(rim) == 0:
        return np.zeros(0, np.int64)
    nodes, index = np.unique(rim, return_inverse=True)
    index = index.reshape(-1, 2)
    graph = coo_matrix((np.ones(len(rim)), (index[:, 0], index[:, 1])), shape=(len(nodes), len(nodes)))
    _, component = connected_components(graph, directed=False)
    return np.bincount(component[index[:, 0]])


def hole_scores(vertices: np.ndarray, faces: np.ndarray, small_edges: int = 12) -> dict[str, float]:
    """How broken a completed surface is: its Euler characteristic (V - E + F of the faces'
    vertices; a sheet with H holes has 1 - H) and its small boundary loops, those of at most
    ``small_edges`` edges (holes of a few voxels, such as a lattice that follows the voxel groups
    leaves), per square metre of surface."""
    from complete.evaluation.metrics import mesh_area

    f = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(f) == 0:
        return {"euler": 0.0, "small_holes_per_m2": float("nan"), "loops": 0.0}
    edges = _edge_counts(f)
    loops = boundary_loops(f, edges)
    area = mesh_area(np.asarray(vertices), f)
    return {"euler": float(len(np.unique(f)) - len(edges[0]) + len(f)),
            "small_holes_per_m2": float((loops <= small_edges).sum() / area) if area > 0 else float("nan"),
            "loops": float(len(loops))}
