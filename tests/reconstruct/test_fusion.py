"""Fusion of analytic scenes against their exact geometry."""
import numpy as np
import pytest

from reconstruct.fusion import FusionConfig, TSDFFusion
from reconstruct.runtime.errors import InputError
from reconstruct.types import TRUNCATION_VOXELS
from tests.conftest import NEIGHBOURHOOD, ROOM_BOX, depth_margin

VOXEL = 0.05
SDF_ATOL_VOXELS = 0.5  # the bound on near-surface TSDF error
SDF_WITHIN_FRACTION = 0.95  # projective TSDF overestimates distance at grazing views; most voxels hold
FREE_MARGIN_M = 0.5  # seen through by at least this much by every view: known free at every level
# Known space is resolved to the coarsest level's voxels at the edges of the views (finer levels
# inherit free space from it), so the checks keep one coarsest voxel away from the view borders.
COARSEST = VOXEL * 4


@pytest.fixture(scope="module")
def fused(room_frames):
    fusion = TSDFFusion(FusionConfig(voxel_size=VOXEL, max_depth=4.0))
    for frame in room_frames:
        fusion.integrate(frame)
    return fusion.export()


def _centres(grid):
    ijk = np.argwhere(np.ones(grid.shape, bool))
    return ijk, grid.voxel_to_world(ijk)


def test_levels_nest(fused):
    fine = fused.levels[0]
    for level, grid in enumerate(fused.levels):
        assert grid.shape == tuple(s // 2 ** level for s in fine.shape)
        assert grid.voxel_size == pytest.approx(VOXEL * 2 ** level)
        # Coarse voxel 0 is centred on the fine voxels 0 .. 2**level - 1 it covers.
        expected = fine.voxel_to_world([[(2 ** level - 1) / 2] * 3])[0]
        np.testing.assert_allclose(grid.origin, expected, atol=1e-9)


@pytest.mark.parametrize("level", [0, 1, 2])
def test_near_surface_tsdf_matches_true_distance(fused, room_scene, level):
    import open3d.core as o3c

    grid = fused.levels[level]
    ijk, points = _centres(grid)
    band = grid.known.reshape(-1) & (np.abs(grid.tsdf.reshape(-1)) < 1.0) & (grid.weight.reshape(-1) > 0)
    # Unsigned distance: the scene's solids are thicker than the band, so |TSDF| is comparable.
    distance = room_scene.raycasting_scene().compute_distance(
        o3c.Tensor(points[band].astype(np.float32))).numpy() / grid.voxel_size
    error = np.abs(np.abs(grid.tsdf.reshape(-1)[band]) - distance)
    assert band.sum() > 1000
    assert np.mean(error < SDF_ATOL_VOXELS) >= SDF_WITHIN_FRACTION, np.percentile(error, [50, 90, 95, 99])
    assert np.median(error) < 0.2


@pytest.mark.parametrize("level", [0, 1, 2])
def test_free_space_in_front_of_cameras_is_known(fused, room_frames, level):
    grid = fused.levels[level]
    _, points = _centres(grid)
    trunc = TRUNCATION_VOXELS * grid.voxel_size
    seen_through = np.ones(len(points), bool)
    for shift in NEIGHBOURHOOD * COARSEST:
        idx = np.flatnonzero(seen_through)
        _, smallest, _ = depth_margin(points[idx] + shift, room_frames, 4.0, behind=trunc)
        seen_through[idx] = np.isfinite(smallest) & (smallest > FREE_MARGIN_M)
    assert seen_through.sum() > 20
    known = grid.known.reshape(-1)[seen_through]
    assert known.mean() > 0.99
    assert np.all(grid.tsdf.reshape(-1)[seen_through][known] > 0)


@pytest.mark.parametrize("level", [0, 1])
def test_space_behind_surfaces_is_unknown(fused, level):
    grid = fused.levels[level]
    _, points = _centres(grid)
    # Inside the solid box, deeper than the truncation band plus a voxel (the band is projective).
    depth = (TRUNCATION_VOXELS + 1) * grid.voxel_size
    lo, hi = np.array(ROOM_BOX[0]) + depth, np.array(ROOM_BOX[1]) - depth
    deep_inside = np.all((points > lo) & (points < hi), axis=1)
    assert deep_inside.sum() > 10
    assert not grid.known.reshape(-1)[deep_inside].any()


def test_space_outside_every_view_is_unknown(room_scene):
    from reconstruct.synthetic import RenderedSequence, demo_intrinsics
    from tests.conftest import room_poses

    seq = RenderedSequence(room_scene, demo_intrinsics(160, 120), room_poses(24, half=True))
    frames = [seq[i] for i in range(len(seq))]
    fusion = TSDFFusion(FusionConfig(voxel_size=VOXEL, max_depth=4.0))
    for frame in frames:
        fusion.integrate(frame)
    grids = fusion.export()
    for grid in grids.levels:
        _, points = _centres(grid)
        unseen = np.ones(len(points), bool)
        for shift in NEIGHBOURHOOD * COARSEST:
            idx = np.flatnonzero(unseen)
            unseen[idx] = ~depth_margin(points[idx] + shift, frames, 4.0 + COARSEST)[0]
        assert unseen.sum() > 100
        assert not grid.known.reshape(-1)[unseen].any()


def test_frame_with_no_valid_depth_is_skipped(room_frames):
    from reconstruct.types import RGBDFrame

    f = room_frames[0]
    blank = RGBDFrame(f.color, np.zeros_like(f.depth), f.intrinsics, f.pose, name="blank.png")
    fusion = TSDFFusion(FusionConfig(voxel_size=0.1))
    assert fusion.integrate(blank) is False
    assert fusion.frames_fused == 0
    with pytest.raises(InputError, match="no surface was fused"):
        fusion.export()


COLOR_WITHIN_FRACTION = 0.9  # voxels at the seams between two albedos blend both colours


def test_fused_colour_is_the_shaded_albedo(fused, room_scene):
    """Level-0 colour near surfaces is the nearest triangle's albedo times the raycaster's shading
    (0.35 to 1), the same factor on every channel."""
    import open3d.core as o3c

    grid = fused.levels[0]
    ijk, points = _centres(grid)
    near = (grid.weight.reshape(-1) > 0) & (np.abs(grid.tsdf.reshape(-1)) < 0.5)
    closest = room_scene.raycasting_scene().compute_closest_points(o3c.Tensor(points[near].astype(np.float32)))
    albedo = room_scene.arrays()[2][closest["primitive_ids"].numpy()]
    ratio = grid.color.reshape(-1, 3)[near] / 255.0 / albedo
    consistent = (np.ptp(ratio, axis=1) < 0.1) & (ratio.min(axis=1) > 0.3) & (ratio.max(axis=1) < 1.05)
    assert near.sum() > 1000
    assert consistent.mean() >= COLOR_WITHIN_FRACTION, np.percentile(np.ptp(ratio, axis=1), [50, 90])


def test_blocks_hold_the_voxels_that_export_writes(room_frames):
    """The sparse read-out (which the mesh-only pipeline meshes) and the dense grids agree on every
    voxel, with positions through a rotated aligned frame."""
    a = np.radians(25)
    world_from_aligned = np.eye(4)
    world_from_aligned[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    world_from_aligned[:3, 3] = [0.3, -0.1, 0.2]
    fusion = TSDFFusion(FusionConfig(voxel_size=VOXEL, max_depth=4.0), world_from_aligned)
    for frame in room_frames[::3]:
        fusion.integrate(frame)
    dense = fusion.export().levels[0]
    blocks = fusion.blocks(0)
    b = blocks.block_resolution
    lattice = (blocks.keys[:, None, :] * b + np.argwhere(np.ones((b, b, b), bool))[None]).reshape(-1, 3)
    ijk = dense.world_to_voxel(blocks.voxel_to_world(lattice))
    np.testing.assert_allclose(ijk, np.rint(ijk), atol=1e-6)  # the same lattice
    ijk = np.rint(ijk).astype(int)
    inside = np.all((ijk >= 0) & (ijk < dense.shape), axis=1)
    assert inside.mean() > 0.8  # the rest lies outside the bounds of the surface seen twice
    i, j, k = ijk[inside].T
    weight = blocks.weight.reshape(-1)[inside]
    np.testing.assert_array_equal(weight, dense.weight[i, j, k])
    seen = weight > 0
    np.testing.assert_allclose(blocks.tsdf.reshape(-1)[inside][seen], dense.tsdf[i, j, k][seen], atol=1e-6)
    np.testing.assert_array_equal(blocks.color.reshape(-1, 3)[inside], dense.color[i, j, k])
    assert fusion.fused_voxels(0) == np.count_nonzero(blocks.weight) > 10000


def test_frames_kilometres_apart_fail_the_survey_in_one_line(room_frames):
    from dataclasses import replace

    far = np.eye(4)
    far[:3, 3] = (2000.0, 0.0, 1500.0)  # one camera 2.5 km off: a pose in millimetres, or a lost track
    fusion = TSDFFusion(FusionConfig(voxel_size=0.094, levels=1), carve=False, color=False)
    fusion.integrate(room_frames[0])
    fusion.integrate(replace(room_frames[1], pose=far @ room_frames[1].pose))
    with pytest.raises(InputError, match=r"the fused frames span \d+ x \d+ x \d+ m, more than a building: the camera "
                                         r"poses are probably wrong"):
        fusion.surface_samples(0)
