"""Training pairs: targets against the geometry, holes in the input, crops."""
import dataclasses

import numpy as np
import pytest

from complete.data.format import holds_object, window
from complete.synth.pairs import CropConfig, Targets, sample_crops, voxel_centres
from reconstruct.types import TRUNCATION_VOXELS
from semantics.labels import CLASS_ID, STRUCTURAL


def point_triangle_distance(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(P, T) exact distances from points (P, 3) to triangles (T, 3, 3), the slow obvious way:
    the closest of the projection onto the plane (when inside) and the three edges."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    p = points[:, None, :]
    h = np.einsum("ptk,tk->pt", p - a, n)
    q = p - h[..., None] * n
    inside = np.ones(h.shape, bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ptk,tk->pt", np.cross(v - u, q - u), n) >= 0
    best = np.where(inside, np.abs(h), np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        t = np.clip(np.einsum("ptk,tk->pt", p - u, e) / np.einsum("tk,tk->t", e, e), 0, 1)
        best = np.minimum(best, np.linalg.norm(p - (u + t[..., None] * e), axis=-1))
    return best


SAMPLE = 300
DISTANCE_ATOL_VOXELS = 1e-3  # float32 closest-point queries against float64 brute force


@pytest.mark.parametrize("level", [0, 1, 2])
def test_tdf_is_the_truncated_distance_to_the_mesh(small_pair, level):
    """Random voxels near and far from surfaces; also checks that refining only near coarse
    surfaces loses no voxel."""
    grid, target = small_pair.grids.levels[level], small_pair.targets[level]
    scene = small_pair.scene
    rng = np.random.default_rng(level)
    centres = voxel_centres(grid)
    tdf = target.tdf.reshape(-1)
    near = np.flatnonzero(tdf < TRUNCATION_VOXELS)
    far = np.flatnonzero(tdf >= TRUNCATION_VOXELS)
    picks = np.concatenate([rng.choice(near, SAMPLE // 2), rng.choice(far, SAMPLE // 2)])
    d = point_triangle_distance(centres[picks].astype(np.float64), scene.vertices[scene.triangles].astype(np.float64))
    expected = np.minimum(d.min(axis=1) / grid.voxel_size, TRUNCATION_VOXELS)
    np.testing.assert_allclose(tdf[picks], expected, atol=DISTANCE_ATOL_VOXELS)


def test_tdf_is_about_zero_on_surfaces_and_three_far_from_them(small_pair):
    grid, target = small_pair.grids.finest, small_pair.targets[0]
    scene = small_pair.scene
    rng = np.random.default_rng(0)
    tri = scene.vertices[scene.triangles].astype(np.float64)
    pick = rng.integers(0, len(tri), 500)
    w = rng.dirichlet([1, 1, 1], 500)
    on_surface = np.einsum("pk,pkd->pd", w, tri[pick])
    ijk = np.round(grid.world_to_voxel(on_surface)).astype(int)
    ok = np.all((ijk >= 0) & (ijk < grid.shape), axis=1)
    # The nearest voxel centre is at most half a voxel's diagonal from the surface point.
    assert target.tdf[tuple(ijk[ok].T)].max() <= np.sqrt(3) / 2 + 1e-3
    assert np.median(target.tdf[tuple(ijk[ok].T)]) < 0.6
    # Far from everything (the middle of the room, a metre above the floor: about 10 voxels from
    # the nearest triangle in this scene), exactly 3.
    middle = np.round(grid.world_to_voxel(np.array([[1.5, 1.3, 1.5]]))).astype(int)[0]
    d = point_triangle_distance(grid.voxel_to_world(middle[None]).astype(np.float64), tri).min()
    assert d > TRUNCATION_VOXELS * grid.voxel_size, "the scene's middle should be clear of every surface"
    assert target.tdf[tuple(middle)] == TRUNCATION_VOXELS


LABEL_TIE_M = 1e-4  # a voxel equidistant from two classes may take either


@pytest.mark.parametrize("level", [0, 1])
def test_labels_are_the_class_of_the_nearest_triangle(two_room_pair, level):
    grid, target = two_room_pair.grids.levels[level], two_room_pair.targets[level]
    scene = two_room_pair.scene
    rng = np.random.default_rng(1)
    near = np.flatnonzero(target.tdf.reshape(-1) < TRUNCATION_VOXELS)
    picks = rng.choice(near, 200, replace=False)
    d = point_triangle_distance(voxel_centres(grid)[picks].astype(np.float64),
                                scene.vertices[scene.triangles].astype(np.float64))
    labels = target.labels.reshape(-1)[picks]
    for row, label in zip(d, labels):
        assert row[scene.labels == label].min() <= row.min() + LABEL_TIE_M, (label, row.min())
    assert np.all(target.labels[target.tdf >= TRUNCATION_VOXELS] == CLASS_ID["empty"])
    classes = set(np.unique(labels)) - set(STRUCTURAL)
    assert classes, "the sample should reach furniture, not only walls"


def test_partial_input_has_holes_where_the_target_has_surface(two_room_pair):
    """Completion has something to fill: inside the rooms, part of the true surface was never seen."""
    scene = two_room_pair.scene
    for grid, target in zip(two_room_pair.grids.levels, two_room_pair.targets):
        surface = target.tdf < 0.5
        centres = voxel_centres(grid).reshape(grid.shape + (3,))
        indoors = scene.inside_room(centres[..., [0, 2]].reshape(-1, 2), margin=0.3).reshape(grid.shape)
        inner = surface & indoors
        unknown = ~grid.known[inner]
        assert inner.sum() > 100
        assert 0.03 < unknown.mean() < 0.9, unknown.mean()
        assert grid.known[inner].mean() > 0.1  # and much of it was scanned


def test_window_pads_outside_the_array():
    a = np.arange(27, dtype=np.float32).reshape(3, 3, 3)
    w = window(a, (-1, 1, 2), (3, 3, 3), np.float32(-7))
    assert w.shape == (3, 3, 3)
    assert w[0, 0, 0] == -7 and w[1, 0, 0] == a[0, 1, 2] and w[1, 2, 0] == -7


def test_crops_have_the_paper_sizes_and_nest_in_the_coarser_targets(two_room_pair):
    crops = sample_crops(two_room_pair, CropConfig(), np.random.default_rng(0))
    sizes = [(32, 64, 32), (32, 32, 32), (32, 16, 32)]
    for level, (c, size) in enumerate(zip(crops, sizes)):
        assert len(c) > 0
        assert c.input_tsdf.shape[1:] == size and c.target_labels.shape[1:] == size
        assert np.all(c.start % 2 == 0)
        # 3 m tall at every level
        assert size[1] * two_room_pair.grids.levels[level].voxel_size == pytest.approx(3.0, abs=0.02)
        if level < 2:
            parent = two_room_pair.targets[level + 1]
            k = len(c) - 1
            expected = window(parent.tdf, c.start[k] // 2, np.array(size) // 2, np.float32(3))
            np.testing.assert_array_equal(c.coarse_tdf[k], expected)
        np.testing.assert_allclose(c.origin, two_room_pair.grids.levels[level].origin + c.start * two_room_pair.grids.levels[level].voxel_size)


def test_structure_only_crops_are_mostly_dropped(two_room_pair):
    crops = sample_crops(two_room_pair, CropConfig(keep_structural_only=0.0), np.random.default_rng(0))
    for c in crops:
        assert all(holds_object(l, t) for l, t in zip(c.target_labels, c.target_tdf))
    # The same scene with every surface relabelled as wall: only the 10% lottery keeps crops.
    walls = [Targets(t.tdf, np.where(t.labels > 0, CLASS_ID["wall"], 0).astype(np.uint8)) for t in two_room_pair.targets]
    bare = dataclasses.replace(two_room_pair, targets=tuple(walls))
    kept = [sum(len(c) for c in sample_crops(bare, CropConfig(keep_structural_only=f), np.random.default_rng(s)))
            for f in (0.0, 1.0, 0.1) for s in range(1 if f < 0.1 or f == 1.0 else 20)]
    assert kept[0] == 0 and kept[1] > 0
    assert 0.02 < np.mean(kept[2:]) / kept[1] < 0.25


def test_has_objects():
    labels = np.zeros((4, 4, 4), np.uint8)
    tdf = np.full((4, 4, 4), 3.0, np.float32)
    labels[0, 0, 0], tdf[0, 0, 0] = CLASS_ID["wall"], 0.2
    assert not holds_object(labels, tdf)
    labels[1, 1, 1], tdf[1, 1, 1] = CLASS_ID["chair"], 0.5
    assert holds_object(labels, tdf)


def test_a_scans_grid_covers_what_lies_near_its_cameras():
    from complete.synth.pairs import grid_bounds
    from complete.synth.scene import PRESETS, generate_scene

    scene = generate_scene(5, PRESETS["large"])
    whole = grid_bounds(scene, 0.2)
    np.testing.assert_allclose(whole, scene.bounds + np.array([[-0.2], [0.2]]))
    cameras = np.array([[scene.bounds[0][0] + 1.0, 1.5, scene.bounds[0][2] + 1.0]])
    part = grid_bounds(scene, 0.2, cameras, reach=2.0)
    np.testing.assert_allclose(part[0], whole[0])  # the cameras stand near the scene's low corner
    np.testing.assert_allclose(part[1][[0, 2]], cameras[0][[0, 2]] + 2.0)  # and the grid ends 2 m past them
    np.testing.assert_allclose(part[:, 1], whole[:, 1])  # full height
    assert np.all(part[1][[0, 2]] < whole[1][[0, 2]])  # mid-apartment
