"""A completion as a mesh (complete.meshing): the signed surface, observed flags, carried labels
and colours, hedged surfaces, holes."""
import numpy as np
import pytest

from complete.config import CompletionConfig
from complete.meshing import (carried_colors, enclosed_holes, extract_completion_mesh, observed_surface,
                              signed_completion_field)
from reconstruct.types import VoxelGrid
from tests.viz.test_mesh import sphere_grid
from viz.mesh import MeshConfig


def test_completion_mesh_is_finished_like_the_fused_mesh():
    """A completion of the sphere plus a speck of a few voxels: the speck is dropped as a small
    piece (MeshConfig.min_component_faces), as the fused-mesh path drops it; labels follow."""
    from complete.types import CompletionResult

    grid = sphere_grid()
    tdf = np.abs(grid.tsdf)
    tdf[2:4, 2:4, 2:4] = 0.0  # a speck far from the sphere
    labels = np.full(grid.shape, 5, np.uint8)
    completion = CompletionResult(tdf, labels, grid)
    everything = extract_completion_mesh(completion, CompletionConfig(min_completed_faces=0), MeshConfig(min_component_faces=0))
    finished = extract_completion_mesh(completion, CompletionConfig(min_completed_faces=0))
    speck = np.linalg.norm(everything.vertices - [0.1, 0.2, 0.3], axis=1) > 0.5
    assert speck.any() and 0 < len(finished.faces) < len(everything.faces)
    assert np.linalg.norm(finished.vertices - [0.1, 0.2, 0.3], axis=1).max() < 0.5
    assert len(finished.labels) == len(finished.vertices) and set(np.unique(finished.labels)) == {5}
    assert np.all(finished.colors[:, 0] == 200)



def test_signed_completion_field_gives_one_surface_where_the_tdf_gives_two():
    """A ball's unsigned field, seen only on one side: iso 1 of the TDF wraps its surface in two
    shells a voxel off; the signed field has one, on the surface, and keeps the fused TSDF where
    the input observed it."""
    from skimage.measure import marching_cubes


    c = np.indices((40, 40, 40)).transpose(1, 2, 3, 0) - 19.5
    d = np.linalg.norm(c, axis=-1) - 10.0  # signed distance to a ball of radius 10, voxels
    tdf = np.clip(np.abs(d), 0, 3).astype(np.float32)
    known = c[..., 0] < -6  # the input saw one side of the ball and the free space in front of it
    tsdf = np.where(known, np.clip(d, -3, 3), -3).astype(np.float32)
    shells = np.linalg.norm(marching_cubes(tdf, 1.0)[0] - 19.5, axis=1)
    assert (shells < 9.5).any() and (shells > 10.5).any()  # the iso-1 TDF: two shells
    field = signed_completion_field(tdf, tsdf, known)
    radii = np.linalg.norm(marching_cubes(field, 0.0)[0] - 19.5, axis=1)
    assert np.abs(radii - 10).max() < 0.7 and np.abs(radii - 10).mean() < 0.25  # iso 1: 1 voxel off
    np.testing.assert_array_equal(field[known & (np.abs(tsdf) < 3)], tsdf[known & (np.abs(tsdf) < 3)])
    assert (field[known & (tsdf >= 1)] > 0).all()  # observed free space stays free


#: A ball of this radius (voxels) in a cube of N voxels, seen only from its +x half.
BALL_N, BALL_RADIUS = 32, 9.0


def half_seen_ball():
    """The fused grid of a ball whose +x half of the grid was fused (weight 5, colours that vary with
    y and z, blue 100) and whose -x half never was, and a completion of the whole ball (its exact
    TDF) labelled floor below the centre and chair above."""
    from complete.types import CompletionResult
    from reconstruct.types import TRUNCATION_VOXELS
    from semantics.labels import CLASS_ID

    n, voxel = BALL_N, 0.05
    ijk = np.indices((n, n, n)).transpose(1, 2, 3, 0)
    sdf = np.linalg.norm(ijk - (n - 1) / 2, axis=-1) - BALL_RADIUS
    fused = ijk[..., 0] >= n // 2
    weight = np.where(fused, 5.0, 0.0).astype(np.float32)
    tsdf = np.where(fused, np.clip(sdf, -TRUNCATION_VOXELS, TRUNCATION_VOXELS), -TRUNCATION_VOXELS).astype(np.float32)
    color = np.zeros((n, n, n, 3), np.uint8)
    color[fused] = np.stack([8 * ijk[..., 1], 8 * ijk[..., 2], np.full((n, n, n), 100)], -1)[fused].astype(np.uint8)
    grid = VoxelGrid(tsdf, fused, voxel, np.zeros(3), np.eye(3), color, weight)
    labels = np.where(ijk[..., 1] < n // 2, CLASS_ID["floor"], CLASS_ID["chair"]).astype(np.uint8)
    return CompletionResult(np.clip(np.abs(sdf), 0, 3).astype(np.float32), labels, grid)


def _voxel_coords(mesh, grid):
    return grid.world_to_voxel(mesh.vertices)


def test_completed_surface_takes_the_colour_of_the_nearest_fused_voxel():
    """rgb: a never-fused voxel gets the colour of the nearest fused one. In the half-seen ball that
    is the voxel straight across the border, (N/2, j, k), so each colour says where it came from."""

    completion = half_seen_ball()
    grid = completion.grid
    rng = np.random.default_rng(0)
    voxels = tuple(rng.integers(0, BALL_N, (3, 500)))
    colors = carried_colors(grid, voxels)
    i, j, k = voxels
    across = np.where((i < BALL_N // 2)[:, None], grid.color[BALL_N // 2, j, k], grid.color[i, j, k])
    assert (i < BALL_N // 2).sum() > 100
    np.testing.assert_array_equal(colors, across)
    mesh = extract_completion_mesh(completion, mesh=MeshConfig(min_component_faces=0))
    unseen = _voxel_coords(mesh, grid)[:, 0] < BALL_N // 2 - 1
    assert unseen.sum() > 100 and np.all(mesh.colors[:, 2] == 100)  # every vertex has a fused colour
    # ... and on the unseen side, the one straight across the border (the vertex's voxel is within a
    # voxel of the vertex, so its y and z are too).
    yz = _voxel_coords(mesh, grid)[unseen, 1:]
    assert np.abs(mesh.colors[unseen, :2] / 8.0 - yz).max() <= 1.0


def test_semantic_colours_are_the_palette_of_the_vertex_labels():
    from semantics.labels import CLASS_ID
    from semantics.palette import PALETTE

    mesh = extract_completion_mesh(half_seen_ball(), mesh=MeshConfig(color="semantic", min_component_faces=0))
    np.testing.assert_array_equal(mesh.colors, PALETTE[mesh.labels])
    assert set(np.unique(mesh.labels)) == {CLASS_ID["floor"], CLASS_ID["chair"]}


@pytest.mark.parametrize("surface", ["tdf", "signed"])
def test_observed_is_where_the_input_saw_the_surface(surface):
    """Vertices on the fused half of the ball are observed, those on the unseen half completed, and a
    speck the completion puts into observed free space is completed too; in both surface modes."""

    ball = half_seen_ball()
    tdf = ball.tdf.copy()
    tdf[26:29, 26:29, 26:29] = 0.0  # a speck in the fused half's free space (its TSDF reads 3 there)
    completion = type(ball)(tdf, ball.labels, ball.grid)
    mesh = extract_completion_mesh(completion, CompletionConfig(surface=surface, min_completed_faces=0),
                                   MeshConfig(min_component_faces=0))
    x = _voxel_coords(mesh, completion.grid)
    speck = np.all(x > 24, axis=1)
    seen_side = (x[:, 0] >= BALL_N // 2 + 1) & ~speck
    unseen_side = x[:, 0] < BALL_N // 2 - 2
    assert speck.sum() > 10 and seen_side.sum() > 100 and unseen_side.sum() > 100
    assert mesh.observed[seen_side].all()
    assert not mesh.observed[unseen_side].any() and not mesh.observed[speck].any()
    assert len(mesh.labels) == len(mesh.colors) == len(mesh.vertices)


def test_the_signed_surface_is_one_surface_with_labels_observed_and_colours():

    completion = half_seen_ball()
    mesh = MeshConfig(min_component_faces=0)
    shells = extract_completion_mesh(completion, CompletionConfig(surface="tdf"), mesh)
    signed = extract_completion_mesh(completion, CompletionConfig(surface="signed"), mesh)
    centre = (BALL_N - 1) / 2
    radii = np.linalg.norm(_voxel_coords(signed, completion.grid) - centre, axis=1)
    assert np.abs(radii - BALL_RADIUS).mean() < 0.3  # one surface, on the ball (iso 1: a voxel off)
    assert len(signed.faces) < 0.7 * len(shells.faces)  # the TDF's iso 1 has a shell either side
    assert signed.labels is not None and signed.observed.any() and not signed.observed.all()
    assert np.all(signed.colors[:, 2] == 100)


def _observed_surface_reference(tsdf, seen):
    """Per voxel, by loops: is any voxel of its 3x3x3 block next to a sign change of the TSDF
    between two seen 6-neighbours?"""
    shape = tsdf.shape
    inside = lambda p: all(0 <= p[a] < shape[a] for a in range(3))  # noqa: E731
    steps = [np.eye(3, dtype=int)[a] * s for a in range(3) for s in (1, -1)]
    near = np.zeros(shape, bool)
    for p in np.ndindex(shape):
        for q in (np.array(p) + s for s in steps):
            if inside(q) and seen[p] and seen[tuple(q)] and (tsdf[p] < 0) != (tsdf[tuple(q)] < 0):
                near[p] = True
    out = np.zeros(shape, bool)
    for p in np.ndindex(shape):
        block = tuple(slice(max(c - 1, 0), c + 2) for c in p)
        out[p] = near[block].any()
    return out


def test_observed_surface_matches_a_per_voxel_reference():

    rng = np.random.default_rng(5)
    shape = (9, 7, 8)
    tsdf = rng.uniform(-3, 3, shape).astype(np.float32)
    tsdf[rng.random(shape) < 0.7] = 3.0  # mostly free, so that the 3x3x3 growth matters
    weight = rng.choice([0.0, 2.0, 5.0], shape).astype(np.float32)
    grid = VoxelGrid(tsdf, weight > 0, 0.1, np.zeros(3), np.eye(3), None, weight)
    expected = _observed_surface_reference(tsdf, weight >= 3)
    assert 0 < expected.sum() < expected.size
    np.testing.assert_array_equal(observed_surface(grid, 3.0), expected)


@pytest.mark.parametrize("config, field, value", [(MeshConfig, "color", "grey"), (CompletionConfig, "surface", "iso")])
def test_configs_refuse_unknown_modes(config, field, value):
    from reconstruct.runtime.errors import InputError

    with pytest.raises(InputError, match=value):
        config(**{field: value})


def hedged_floor(n: int = 16, floor: int = 6) -> np.ndarray:
    """A floor's predicted TDF where the network hedges as it does on real scans: at y = ``floor``
    one voxel group (odd x and z) reads 0.6 instead of 0, and above it every odd x reads 1.05
    under 0.8, pockets at the iso-level that end short of the grid's border (slits along z)."""
    y = np.arange(n, dtype=np.float32)[None, :, None]
    tdf = np.broadcast_to(np.minimum(np.abs(y - floor), 3.0), (n, n, n)).astype(np.float32).copy()
    tdf[:, floor - 1] = 1.1
    tdf[1::2, floor, 1::2] = 0.6
    tdf[:, floor + 1] = 0.9
    tdf[1::2, floor + 1, 2:-2] = 1.05
    tdf[0::2, floor + 2] = 1.3
    tdf[1::2, floor + 2] = 0.8
    return tdf


def column_crossings(field: np.ndarray) -> np.ndarray:
    """(X, Z) how often ``field`` changes sign down each column, inner columns only."""
    signs = np.sign(field[1:-1, :, 1:-1])
    return (np.diff(signs, axis=1) != 0).sum(axis=1)


def test_a_hedged_floor_is_one_sheet_without_holes_or_bubbles(monkeypatch):
    """The signed field of a floor that one voxel group places at 0.6 voxels, with pockets over it:
    every column crosses it exactly twice (its top and its underside), never through a hole or
    round a bubble. Without the hedged-surface and pocket rules a quarter of the columns do not."""
    import complete.meshing as vm

    tdf = hedged_floor()
    unknown = np.zeros(tdf.shape, bool)
    field = vm.signed_completion_field(tdf, np.full(tdf.shape, -3.0, np.float32), unknown)
    assert (column_crossings(field) == 2).all()
    monkeypatch.setattr(vm, "HEDGED_SURFACE_VOXELS", 0.0)
    pockets_only = column_crossings(vm.signed_completion_field(tdf, np.full(tdf.shape, -3.0, np.float32), unknown))
    assert (pockets_only == 0).mean() >= 0.25  # the hedging group's columns: holes
    monkeypatch.setattr(vm, "HEDGED_POCKET_VOXELS", 0.0)
    neither = column_crossings(vm.signed_completion_field(tdf, np.full(tdf.shape, -3.0, np.float32), unknown))
    assert (neither != 2).mean() >= 0.25


def sheet(n: int = 12):
    """A flat square sheet of (n - 1)^2 unit squares, two triangles each, and each face's square (i, j)."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    vertices = np.stack([i.ravel(), np.zeros(n * n), j.ravel()], axis=1).astype(np.float64)
    a = (i[:-1, :-1] * n + j[:-1, :-1]).ravel()
    faces = np.concatenate([np.stack([a, a + 1, a + n], 1), np.stack([a + 1, a + n + 1, a + n], 1)])
    square = np.concatenate([np.stack([i[:-1, :-1].ravel(), j[:-1, :-1].ravel()], 1)] * 2)
    return vertices, faces, square


def test_enclosed_holes_are_the_narrow_pieces_kept_surface_rings():

    vertices, faces, square = sheet()
    si, sj = square.T
    none = np.zeros(len(faces), bool)
    slit = (si == 5) & (sj >= 2) & (sj <= 8)  # a slit a square wide, ringed by kept squares
    assert np.array_equal(enclosed_holes(vertices, faces, slit, none, 2.0), slit)
    wide = (si >= 2) & (si <= 8) & (sj >= 2) & (sj <= 8)  # 7 x 7 squares: its middle is 3.5 from the rim
    assert not enclosed_holes(vertices, faces, wide, none, 2.0).any()
    assert np.array_equal(enclosed_holes(vertices, faces, wide, none, 4.0), wide)
    fixed = slit & (sj == 5)  # a face that a hard rule bars keeps its whole piece out
    assert not enclosed_holes(vertices, faces, slit, fixed, 2.0).any()
    edge = (si == 9) & (sj <= 4)  # a notch from the sheet's border is no hole
    assert not enclosed_holes(vertices, faces, edge, none, 2.0).any()
    both = slit | ((si == 1) & (sj == 1))  # pieces are judged one by one
    assert np.array_equal(enclosed_holes(vertices, faces, both | edge, none, 2.0), both)
