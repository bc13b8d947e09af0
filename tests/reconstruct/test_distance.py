"""Exact distances to a triangle mesh (reconstruct.distance)."""
import numpy as np

from reconstruct.distance import mesh_tdf, surface_distance


def test_mesh_tdf_queries_every_voxel_that_can_be_near():
    """The band that :func:`mesh_tdf` queries against the slow obvious version, every voxel."""
    shape = (20, 12, 16)
    # a box of 12 triangles with edges of up to 25 voxels, partly outside the grid
    corners = np.array([[x, y, z] for x in (3.3, 28.0) for y in (-4.0, 7.6) for z in (2.2, 13.9)])
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                      [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    vertices = corners
    fast = mesh_tdf(vertices, faces, shape)
    centres = np.argwhere(np.ones(shape, bool)).astype(np.float64)
    slow = np.minimum(surface_distance(vertices, faces, centres), 3).reshape(shape)
    assert (slow < 3).any() and (slow == 3).any()
    np.testing.assert_allclose(fast, slow, atol=1e-5)
    assert np.all(mesh_tdf(vertices, faces[:0], shape) == 3)
