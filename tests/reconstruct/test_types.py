import numpy as np
import pytest

from reconstruct.runtime.errors import InputError
from reconstruct.types import Intrinsics, RGBDFrame, VoxelGrid

ROUND_TRIP_ATOL = 1e-9  # metres: float64 arithmetic only


def _rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.radians(degrees)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


def _grid(axes=np.eye(3), origin=(0.0, 0.0, 0.0), shape=(4, 5, 6), voxel=0.05):
    return VoxelGrid(np.zeros(shape, np.float32), np.zeros(shape, bool), voxel, np.array(origin), axes)


@pytest.mark.parametrize("axes", [np.eye(3), _rotation((1, 2, 3), 37.0), _rotation((0, 1, 0), 90.0)])
def test_world_voxel_world_round_trip(axes):
    grid = _grid(axes, origin=(1.5, -0.3, 2.25))
    points = np.random.default_rng(0).uniform(-3, 3, (100, 3))
    np.testing.assert_allclose(grid.voxel_to_world(grid.world_to_voxel(points)), points, atol=ROUND_TRIP_ATOL)
    np.testing.assert_allclose(grid.world_from_grid @ grid.grid_from_world, np.eye(4), atol=1e-12)


def test_origin_is_the_centre_of_voxel_zero_and_y_column_is_up():
    up = _rotation((1, 0, 0), 20.0)
    grid = _grid(up, origin=(1.0, 2.0, 3.0), voxel=0.1)
    np.testing.assert_allclose(grid.voxel_to_world([[0, 0, 0]])[0], [1.0, 2.0, 3.0])
    # One voxel up the grid's y axis moves along axes[:, 1] by one voxel size.
    np.testing.assert_allclose(grid.voxel_to_world([[0, 1, 0]])[0] - grid.origin, 0.1 * up[:, 1])
    np.testing.assert_allclose(grid.world_from_grid @ [2, 3, 4, 1], list(grid.voxel_to_world([[2, 3, 4]])[0]) + [1])


def test_voxel_grid_rejects_a_reflection():
    with pytest.raises(ValueError, match="rotation"):
        _grid(np.diag([1.0, 1.0, -1.0]))


def test_intrinsics_matrix_shape_is_checked():
    with pytest.raises(InputError, match="3x3"):
        Intrinsics.from_matrix(np.eye(2), 640, 480, source="K.txt")


@pytest.mark.parametrize("stride", [1, 4, 7])
def test_pixel_rays_project_back_onto_their_pixel_centres(stride):
    k = Intrinsics(500, 480, 319.5, 239.5, 640, 480)
    rays = k.pixel_rays(stride)
    assert rays.shape == (len(range(stride // 2, 480, stride)), len(range(stride // 2, 640, stride)), 3)
    pixels = 2.5 * rays.reshape(-1, 3) @ k.matrix.T  # points 2.5 m deep, projected
    v, u = np.mgrid[stride // 2: 480: stride, stride // 2: 640: stride]
    np.testing.assert_allclose(pixels[:, :2] / pixels[:, 2:], np.stack([u, v], -1).reshape(-1, 2), atol=1e-9)
    np.testing.assert_array_equal(rays[..., 2], 1.0)


def test_resized_intrinsics_keep_pixel_centres():
    k = Intrinsics(500, 500, 319.5, 239.5, 640, 480).resized(320, 240)
    assert (k.fx, k.cx, k.cy) == (250, 159.5, 119.5)


def test_frame_rejects_mismatched_sizes():
    k = Intrinsics(100, 100, 31.5, 23.5, 64, 48)
    with pytest.raises(InputError, match="depth is 64x48 but color is 32x24"):
        RGBDFrame(np.zeros((24, 32, 3), np.uint8), np.zeros((48, 64), np.float32), k, np.eye(4), name="f0")


def test_frame_rejects_non_finite_pose():
    k = Intrinsics(100, 100, 31.5, 23.5, 64, 48)
    pose = np.eye(4)
    pose[0, 3] = np.nan
    with pytest.raises(InputError, match="f0: pose has non-finite"):
        RGBDFrame(np.zeros((48, 64, 3), np.uint8), np.zeros((48, 64), np.float32), k, pose, name="f0")
