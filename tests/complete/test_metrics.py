"""Completion metrics against hand-computed cases."""
import numpy as np
import pytest

from complete.evaluation.metrics import input_tdf, mesh_metrics, region_masks, tdf_l1


def test_l1_regions_are_the_right_voxel_sets():
    target = np.full((4, 1, 1), 3.0, np.float32)
    target[0] = 0.5          # target surface
    pred = np.full((4, 1, 1), 3.0, np.float32)
    pred[0], pred[1] = 1.0, 1.0  # predicted surface: voxels 0 and 1 (1.0 < 1.5)
    known = np.array([True, True, False, False])[:, None, None]
    masks = region_masks(pred, target, known)
    assert masks["entire"].ravel().tolist() == [True] * 4
    assert masks["predicted_surface"].ravel().tolist() == [True, True, False, False]
    assert masks["target_surface"].ravel().tolist() == [True, False, False, False]
    assert masks["unknown"].ravel().tolist() == [False, False, True, True]
    l1 = tdf_l1(pred, target, known)
    # errors: 0.5, 2.0, 0, 0
    assert l1["entire"] == pytest.approx(2.5 / 4)
    assert l1["predicted_surface"] == pytest.approx(2.5 / 2)
    assert l1["target_surface"] == pytest.approx(0.5)
    assert l1["unknown"] == pytest.approx(0.0)


def test_l1_truncates_at_3_and_an_empty_region_is_nan():
    pred = np.array([5.0, -1.0], np.float32).reshape(2, 1, 1)
    target = np.array([3.0, 0.0], np.float32).reshape(2, 1, 1)
    l1 = tdf_l1(pred, target, np.ones((2, 1, 1), bool))
    assert l1["entire"] == pytest.approx(0.0)  # 5 -> 3, -1 -> 0
    assert np.isnan(l1["unknown"])


def test_input_tdf_is_the_observed_distance_and_truncated_elsewhere():
    tsdf = np.array([-1.0, 2.0, -3.0], np.float32)
    known = np.array([True, True, False])
    np.testing.assert_array_equal(input_tdf(tsdf, known), [1.0, 2.0, 3.0])


def square(z: float, size: float = 1.0):
    v = np.array([[0, 0, z], [size, 0, z], [size, size, z], [0, size, z]], np.float64)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_mesh_metrics_of_two_planes_at_a_known_offset():
    a, fa = square(0.0)
    b, fb = square(0.03)  # 3 cm apart: within a 5 cm threshold, outside a 2 cm one
    m = mesh_metrics(a, fa, b, fb, threshold=0.05, samples=20_000)
    # away from the borders every point is 3 cm from the other plane
    assert m["accuracy"] == pytest.approx(0.03, abs=1e-3) and m["completeness"] == pytest.approx(0.03, abs=1e-3)
    assert m["chamfer"] == pytest.approx(0.03, abs=1e-3) and m["fscore"] == pytest.approx(1.0)
    assert mesh_metrics(a, fa, b, fb, threshold=0.02, samples=20_000)["fscore"] < 0.01


def test_mesh_metrics_see_missing_surface_as_lost_completeness():
    a, fa = square(0.0)
    half, fh = square(0.0, size=0.5)  # a quarter of the reference
    m = mesh_metrics(half, fh, a, fa, samples=20_000)
    assert m["precision"] == pytest.approx(1.0)
    assert m["recall"] == pytest.approx(0.25 + 0.75 * 0.0 + 0.06, abs=0.04)  # the quarter plus a 5 cm rim
    assert m["completeness"] > m["accuracy"]


def test_observed_free_share_counts_points_in_space_the_input_saw_free():
    from complete.evaluation.metrics import observed_free_share
    from reconstruct.types import VoxelGrid

    tsdf = np.full((4, 1, 1), 3.0, np.float32)
    tsdf[1] = 1.0  # near an observed surface: not free
    known = np.array([True, True, True, False])[:, None, None]  # voxel 3 unobserved
    grid = VoxelGrid(tsdf, known, 0.1, np.array([1.0, 0.0, 0.0]))  # voxel i at x = 1 + 0.1 i
    points = np.array([[1.0, 0, 0], [1.1, 0, 0], [1.21, 0, 0], [1.3, 0, 0], [5.0, 0, 0]])
    assert observed_free_share(points, grid) == pytest.approx(2 / 5)  # voxels 0 and 2; 3 unseen, 5 m outside
    assert np.isnan(observed_free_share(np.zeros((0, 3)), grid))


def test_completed_surface_scores_against_a_reference_floor():
    """A reference that observed a floor (the plane y = 0) and the space over and under it, with
    four completed points: on the floor, in the free space over it, under it, and outside."""
    from complete.evaluation.completed import completed_surface_scores
    from reconstruct.types import VoxelGrid

    vs = 0.1
    origin = np.array([-1.0, -1.0, -1.0])
    y = origin[1] + vs * np.arange(20)
    tsdf = np.broadcast_to(np.clip(y / vs, -3, 3)[None, :, None], (20, 20, 20)).astype(np.float32)
    grid = VoxelGrid(tsdf.copy(), np.ones((20, 20, 20), bool), vs, origin)
    plane = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], np.float64)
    faces = np.array([[0, 2, 1], [0, 3, 2]])
    points = np.array([[0.2, 0.0, 0.3], [0.2, 0.5, 0.3], [0.2, -0.3, 0.3], [5.0, 0.0, 0.0]])
    s = completed_surface_scores(points, plane, faces, grid, np.eye(4), threshold=0.05)
    assert s["confirmable"] == 0.75  # the fourth lies outside what the reference observed
    assert s["accuracy"] == pytest.approx(1 / 3)  # of the three it can judge, one lies on its surface
    assert s["seen_free"] == 0.25 and s["below_floor"] == 0.25 and s["outside_room"] == 0.25
    assert np.isnan(completed_surface_scores(np.zeros((0, 3)), plane, faces, grid, np.eye(4))["accuracy"])


def test_completed_faces_are_those_of_completed_vertices_only():
    from complete.evaluation.completed import completed_faces
    from viz.mesh import Mesh

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0]], np.float32)
    f = np.array([[0, 1, 2], [1, 3, 2], [1, 4, 3]], np.int32)
    mesh = Mesh(v, f, observed=np.array([1, 0, 0, 0, 0], bool))
    np.testing.assert_array_equal(completed_faces(mesh), f[1:])  # the first touches an observed vertex
    assert len(completed_faces(Mesh(v, f))) == 0  # a fused mesh has no completed surface


def _sheet_with_holes(n: int = 8, holes=((2, 2), (5, 5))):
    """An n x n grid of unit squares in the plane z = 0, two triangles each, with the squares at
    ``holes`` left out."""
    v = np.array([[i, j, 0] for j in range(n + 1) for i in range(n + 1)], np.float64)
    faces = []
    for j in range(n):
        for i in range(n):
            if (i, j) in holes:
                continue
            a, b, c, d = j * (n + 1) + i, j * (n + 1) + i + 1, (j + 1) * (n + 1) + i, (j + 1) * (n + 1) + i + 1
            faces += [[a, b, d], [a, d, c]]
    return v, np.array(faces)


def test_boundary_loops_and_holes_of_a_sheet():
    from complete.evaluation.completed import boundary_loops, hole_scores

    v, f = _sheet_with_holes()
    assert sorted(boundary_loops(f).tolist()) == [4, 4, 32]  # two one-square holes and the border
    s = hole_scores(v, f, small_edges=12)
    assert s["euler"] == 1 - 2  # a disc with two holes
    assert s["loops"] == 3 and s["small_holes_per_m2"] == pytest.approx(2 / (64 - 2))
    whole = hole_scores(*_sheet_with_holes(holes=()))
    assert whole["euler"] == 1 and whole["small_holes_per_m2"] == 0
