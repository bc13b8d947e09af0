"""Marching cubes on analytic grids, and mesh export."""
import numpy as np
import pytest

from reconstruct.types import VoxelGrid
from viz.export import write_mesh
from viz.mesh import Mesh, MeshConfig, drop_small_components, extract_mesh, observed_cells

RADIUS_ATOL = 0.02  # metres: marching cubes on a 2 cm grid is within a fraction of a voxel


def sphere_grid(radius=0.3, voxel=0.02, n=40, centre=(0.1, 0.2, 0.3)):
    origin = np.array(centre) - voxel * (n - 1) / 2
    ijk = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1)
    points = origin + voxel * ijk
    sdf = (np.linalg.norm(points - centre, axis=-1) - radius) / voxel
    tsdf = np.clip(sdf, -3, 3).astype(np.float32)
    color = np.zeros((n, n, n, 3), np.uint8)
    color[..., 0] = 200
    return VoxelGrid(tsdf, np.ones(tsdf.shape, bool), voxel, origin, np.eye(3), color,
                     np.full(tsdf.shape, 5.0, np.float32))


def test_sphere_vertices_lie_on_the_sphere_and_faces_point_out():
    grid = sphere_grid()
    mesh = extract_mesh(grid)
    centre = np.array([0.1, 0.2, 0.3])
    r = np.linalg.norm(mesh.vertices - centre, axis=1)
    assert np.abs(r - 0.3).max() < RADIUS_ATOL
    v = mesh.vertices[mesh.faces]
    normals = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    outward = np.einsum("ij,ij->i", normals, v.mean(axis=1) - centre)
    assert np.mean(outward > 0) > 0.99
    assert np.all(mesh.colors[:, 0] == 200)


def test_no_surface_at_the_border_of_unobserved_space():
    grid = sphere_grid()
    weight = grid.weight.copy()
    weight[:20] = 0  # half the grid never observed
    half = VoxelGrid(grid.tsdf, grid.known, grid.voxel_size, grid.origin, grid.axes, grid.color, weight)
    mesh = extract_mesh(half, MeshConfig(min_component_faces=0))
    # Only the observed half of the sphere remains, nothing on the cut plane x = const.
    assert mesh.vertices[:, 0].min() >= grid.voxel_to_world([[20, 0, 0]])[0, 0] - 1e-6
    assert 0 < len(mesh.faces) < len(extract_mesh(grid).faces)


def test_rotated_grid_meshes_in_world_coordinates():
    grid = sphere_grid()
    a = np.radians(30)
    axes = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rotated = VoxelGrid(grid.tsdf, grid.known, grid.voxel_size, grid.origin, axes, grid.color, grid.weight)
    mesh = extract_mesh(rotated)
    centre = rotated.voxel_to_world([[19.5, 19.5, 19.5]])[0]
    assert np.abs(np.linalg.norm(mesh.vertices - centre, axis=1) - 0.3).max() < RADIUS_ATOL


def test_small_components_are_dropped():
    faces = np.array([[0, 1, 2], [1, 2, 3], [4, 5, 6]])
    kept = drop_small_components(faces, 7, min_faces=2)
    np.testing.assert_array_equal(kept, faces[:2])


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_export_round_trip(tmp_path, suffix):
    import trimesh

    mesh = extract_mesh(sphere_grid())
    path = write_mesh(mesh, tmp_path / f"sphere{suffix}")
    loaded = trimesh.load(path, process=False, force="mesh")
    assert len(loaded.faces) == len(mesh.faces)
    np.testing.assert_allclose(loaded.bounds, mesh.bounds, atol=1e-5)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left


def test_ply_is_binary_with_vertex_colours(tmp_path):
    path = write_mesh(extract_mesh(sphere_grid()), tmp_path / "s.ply")
    header = path.read_bytes()[:400]
    assert b"format binary_little_endian" in header and b"property uchar red" in header


def test_mesh_validates_shapes():
    with pytest.raises(ValueError, match="colors"):
        Mesh(np.zeros((3, 3), np.float32), np.zeros((1, 3), np.int32), colors=np.zeros((2, 3), np.uint8))


def _face_set(vertices, faces):
    return np.sort(np.round(vertices[faces].reshape(-1, 9), 4), axis=0)


def test_observed_cell_mask_matches_a_per_cell_reference():
    """The fast path (scikit-image with the eroded mask) against the slow obvious one: marching
    cubes on the whole volume, then keep the faces whose cell has eight observed corners."""
    from skimage.measure import marching_cubes

    rng = np.random.default_rng(3)
    x = np.linspace(-1, 1, 24)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    volume = (np.sqrt(X ** 2 + 1.3 * Y ** 2 + Z ** 2) - 0.7 + 0.05 * np.sin(7 * X)).astype(np.float32)
    observed = rng.random(volume.shape) > 0.15
    v_all, f_all, _, _ = marching_cubes(volume, 0.0, allow_degenerate=True)
    cell = np.floor(v_all[f_all].mean(axis=1)).astype(int)
    corners_seen = np.ones(len(cell), bool)
    for offset in np.ndindex(2, 2, 2):
        c = cell + offset
        corners_seen &= observed[c[:, 0], c[:, 1], c[:, 2]]
    v, f, _, _ = marching_cubes(volume, 0.0, allow_degenerate=True, mask=observed_cells(observed))
    assert 0 < len(f) < len(f_all)
    np.testing.assert_array_equal(_face_set(v, f), _face_set(v_all, f_all[corners_seen]))


def test_grid_behind_surfaces_everywhere_gives_an_empty_mesh():
    tsdf = np.full((6, 6, 6), -2.0, np.float32)
    grid = VoxelGrid(tsdf, np.ones(tsdf.shape, bool), 0.05, np.zeros(3))
    assert len(extract_mesh(grid).faces) == 0


def blocks_of(grid: VoxelGrid, b: int, first: np.ndarray, drop: float = 0.0, seed: int = 0):
    """The blocks of ``b^3`` voxels over a dense grid whose voxel 0 is lattice voxel ``first``:
    the ones that hold fused voxels, less a random ``drop`` fraction of them. Returns the
    :class:`BlockGrid` and the dense grid with zero weight outside the blocks kept."""
    from reconstruct.types import BlockGrid

    shape = np.array(grid.shape)
    lo, hi = first // b, -(-(first + shape) // b)
    keys = np.stack(np.meshgrid(*[np.arange(l, h) for l, h in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    tsdf, weight, color, kept = [], [], [], []
    for key in keys:
        start = key * b - first
        window = tuple(slice(max(s, 0), min(s + b, n)) for s, n in zip(start, shape))
        into = tuple(slice(w.start - s, w.stop - s) for w, s in zip(window, start))
        block = [np.full((b, b, b), 3.0, np.float32), np.zeros((b, b, b), np.float32), np.zeros((b, b, b, 3), np.uint8)]
        block[0][into], block[1][into], block[2][into] = grid.tsdf[window], grid.weight[window], grid.color[window]
        if block[1].any() and rng.random() >= drop:
            for out, a in zip((tsdf, weight, color), block):
                out.append(a)
            kept.append(key)
    blocks = BlockGrid(np.array(kept), np.stack(tsdf), np.stack(weight), grid.voxel_size,
                       grid.voxel_to_world([-first])[0], grid.axes, np.stack(color))
    dense_weight = np.zeros(grid.shape, np.float32)
    for key, w in zip(blocks.keys, weight):
        start = key * b - first
        window = tuple(slice(max(s, 0), min(s + b, n)) for s, n in zip(start, shape))
        dense_weight[window] = w[tuple(slice(w_.start - s, w_.stop - s) for w_, s in zip(window, start))]
    return blocks, VoxelGrid(grid.tsdf, grid.known, grid.voxel_size, grid.origin, grid.axes, grid.color, dense_weight)


def assert_same_mesh(a: Mesh, b: Mesh, voxel: float):
    """The same vertices (to 1e-4 voxels, one to one), faces and colours, in any order."""
    from scipy.spatial import cKDTree

    assert len(a.vertices) == len(b.vertices) and len(a.faces) == len(b.faces)
    distance, index = cKDTree(a.vertices).query(b.vertices)
    assert distance.max() < 1e-4 * voxel
    assert len(np.unique(index)) == len(index)
    assert {tuple(sorted(f)) for f in index[b.faces].tolist()} == {tuple(sorted(f)) for f in a.faces.tolist()}
    np.testing.assert_array_equal(a.colors[index], b.colors)


@pytest.mark.parametrize("b, first, drop", [(8, (-13, 6, 5), 0.0), (4, (3, -9, 0), 0.1), (5, (0, 0, 0), 0.2)])
def test_block_mesh_is_the_dense_mesh_of_the_same_voxels(b, first, drop):
    """Marching cubes block by block (padded, stacked, welded) finds exactly the surface of the
    dense grid that holds the same voxels, also where blocks are missing."""
    from viz.mesh import extract_block_mesh

    grid = sphere_grid(n=44)
    a = np.radians(20)
    axes = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    ijk = np.stack(np.meshgrid(*[np.arange(44)] * 3, indexing="ij"), -1)
    color = (ijk * 5 % 256).astype(np.uint8)  # a different colour at each voxel
    grid = VoxelGrid(grid.tsdf, grid.known, grid.voxel_size, grid.origin, axes, color, grid.weight)
    blocks, dense = blocks_of(grid, b, np.array(first), drop)
    config = MeshConfig(min_component_faces=0)
    expected = extract_mesh(dense, config)
    assert len(expected.faces) > 1000
    assert_same_mesh(expected, extract_block_mesh(blocks, config), grid.voxel_size)
    if drop == 0:  # a closed sphere: one piece, every edge in two faces
        mesh = extract_block_mesh(blocks)
        edges = np.sort(np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]]), axis=1)
        _, count = np.unique(edges, axis=0, return_counts=True)
        assert np.all(count == 2)


def test_block_index_finds_rows_with_either_table():
    from viz.mesh import BlockIndex

    rng = np.random.default_rng(3)
    keys = np.unique(rng.integers(-6, 7, (300, 3)), axis=0)
    rng.shuffle(keys)
    queries = np.concatenate([keys, rng.integers(-9, 10, (500, 3))])  # present, absent and outside
    expected = np.array([next((i for i, k in enumerate(keys) if tuple(k) == tuple(q)), -1) for q in queries])
    for limit in (1 << 24, 0):  # the dense table, then the sorted codes
        np.testing.assert_array_equal(BlockIndex(keys, dense_limit=limit).rows(queries), expected)
